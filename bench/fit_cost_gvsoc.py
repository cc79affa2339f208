"""Fit the cost model's ESTIMATE of conv layers to GVSoC gap8_revc measurements; held-out error.

Runs a fitting set of graphs (FCNN-shaped at other sizes/widths, and tests/random_graphs.py
kinds) on GVSoC through `verify --backend gvsoc`'s code path, and fits, over their conv
layers, measured cycles = a[path] * kernel-model compute cycles + b * tiles + c + d * exposed
DMA cycles, one scale per kernel path (planner/cost.py conv_path: plane, simd, scalar), by least
squares (no coefficient below 0) on the relative error (each row divided by its measurement, so
small layers count as much as big ones). The exposed DMA is what the planner's estimate leaves
exposed (its first load and last store per layer, or DMA-bound tiles) at the target's assumed
dma.* rates; d multiplies the conv layers' DMA cycles in the planner (cost.calibration), so the
fit is the estimate the planner then makes. Then it prints, for the conv layers of held-out graphs (the FCNN's own shapes among
them), the uncalibrated kernel model's error and the fitted model's error.

With --write it stores a, b, c, d as targets/gap8.json's "cost_fit" (planner/cost.py
calibration applies them to every conv layer). That changes the planner's tile choices, so the
graphs are planned with the calibration in force when measured: rerun after writing until the
fit is stable (each run plans with the fit the previous one wrote).

    .venv/bin/python bench/fit_cost_gvsoc.py [--json fit.json] [--write]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from d2d_deploy.verify import gvsoc as verify_gvsoc
from network_args import testing  # the test graphs (tests/random_graphs.py)
from d2d_deploy import targets
from d2d_deploy.atomic import write_text_atomic
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner import cost
from d2d_deploy.planner.tiler import layer_geometry
from d2d_deploy.targets import load_target
from d2d_deploy.verify import load_frames, verify_backend

FIT = [("fcnn 96px w0.5", lambda: testing.fcnn_like_graph(seed=1, input_size=96, width=0.5)),
       ("fcnn 128px w1.5", lambda: testing.fcnn_like_graph(seed=2, input_size=128, width=1.5)),
       ("fcnn 144px w1", lambda: testing.fcnn_like_graph(seed=3, input_size=144, width=1.0)),
       ("conv3x3_s1", lambda: testing.random_graph("conv3x3_s1", seed=11)),
       ("conv3x3_s2", lambda: testing.random_graph("conv3x3_s2", seed=12)),
       ("pointwise", lambda: testing.random_graph("pointwise", seed=13))]
HELD_OUT = [("fcnn 160px w1 (the FCNN's shapes)", lambda: testing.fcnn_like_graph(seed=0)),
            ("conv5x5", lambda: testing.random_graph("conv5x5", seed=14)),
            ("int8_act", lambda: testing.random_graph("int8_act", seed=15))]


def measure(name: str, graph, tmp: Path) -> list[dict]:
    """Per conv layer: estimate (compute, total), tiles, GVSoC cycles."""
    plan = plan_network(graph, load_target("gap8"))
    project = tmp / name.replace(" ", "_").replace("(", "").replace(")", "").replace("'", "")
    write_project(project, generate(graph, plan))
    images = load_frames(graph, 1, seed=0)
    options = {"build": str(project)}
    outputs = verify_gvsoc.run_gvsoc(graph, images, options)
    if not verify_backend(graph, images, outputs).ok:
        raise SystemExit(f"{name}: GVSoC output differs from the simulator")
    rows = []
    for m in options["backend_data"]["gvsoc"]["layers"]:
        if m["op"] == "conv":
            lp = plan.layer(m["name"])
            fit = cost.calibration(layer_geometry(graph, graph.layer(m["name"])), plan.target)
            rows.append({"graph": name, "layer": m["name"],  # exposed DMA at the target's dma.* rates
                         "dma_exposed_cycles": (lp.est["cycles"] - lp.est["compute_cycles"] - fit["per_layer_cycles"])
                         / fit["dma_scale"],
                         "path": cost.conv_path(layer_geometry(graph, graph.layer(m["name"]))),
                         "est_cycles": lp.est["cycles"], "model_compute_cycles": lp.est["model_compute_cycles"],
                         "tiles": len(lp.tiles), "measured_cycles": m["cycles"]})
    return rows


def write_fit(coef, n_fit: int) -> Path:
    """Store the fit as targets/gap8.json's last field, "cost_fit" (the rest of the file kept as written)."""
    path = Path(targets.__file__).with_name("gap8.json")
    text = path.read_text()
    if "cost_fit" in json.loads(text):  # it is the last field: cut it off
        text = text[:text.index('"cost_fit"')].rstrip().rstrip(",") + "\n}"
    fit = {"source": f"bench/fit_cost_gvsoc.py --write: least squares on {n_fit} conv layers measured on GVSoC "
                     f"gap8_revc ({', '.join(n for n, _ in FIT)}); held-out error printed by the same script",
           "conv_scale": {p: round(float(a), 3) for p, a in zip(cost.CONV_PATHS, coef)},
           "conv_per_tile_cycles": int(round(float(coef[3]))), "conv_per_layer_cycles": int(round(float(coef[4]))),
           "conv_dma_scale": round(float(coef[5]), 3)}
    body = text.rstrip()[:-1].rstrip()  # without the closing brace
    text = f'{body},\n  "cost_fit": {json.dumps(fit)}\n}}\n'
    json.loads(text)  # still one valid target
    write_text_atomic(path, text)
    return path


def fit_nonnegative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least squares with every coefficient >= 0 (a negative cycle count is no cost: the target
    file refuses one): a coefficient that comes out negative is fixed at 0 and the rest refitted."""
    free = np.ones(a.shape[1], dtype=bool)
    while True:
        coef = np.zeros(a.shape[1])
        coef[free], *_ = np.linalg.lstsq(a[:, free], b, rcond=None)
        if (coef >= 0).all():
            return coef
        free &= coef > 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the fit and the per-layer rows as JSON")
    ap.add_argument("--write", action="store_true", help="store the fit as targets/gap8.json's cost_fit")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fit_cost_") as tmp:
        fit_rows = [r for name, make in FIT for r in measure(name, make(), Path(tmp))]
        held_rows = [r for name, make in HELD_OUT for r in measure(name, make(), Path(tmp))]
    def features(r):
        return ([r["model_compute_cycles"] * (r["path"] == p) for p in cost.CONV_PATHS]
                + [r["tiles"], 1.0, r["dma_exposed_cycles"]])

    x = np.array([features(r) for r in fit_rows])
    measured = np.array([r["measured_cycles"] for r in fit_rows])
    coef = fit_nonnegative(x / measured[:, None], np.ones(len(fit_rows)))
    print(f"fitted on {len(fit_rows)} conv layers of: {', '.join(n for n, _ in FIT)}")
    scales = " / ".join(f"{p} {a:.3f}" for p, a in zip(cost.CONV_PATHS, coef))
    print(f"GVSoC gap8_revc cycles = [{scales}] x kernel-model compute cycles (by conv path) + "
          f"{coef[3]:,.0f} x tiles + {coef[4]:,.0f} + {coef[5]:.3f} x exposed DMA cycles (at the target's dma.* rates)")
    print(f"planned with {'the cost_fit in force' if 'cost_fit' in load_target('gap8') else 'no cost_fit'}; "
          "est = the planner's ESTIMATE of the layer")
    print(f"{'set':<9}{'graph':<36}{'layer':<10}{'measured':>11}{'estimate':>11}{'err':>8}{'fitted':>11}{'err':>8}")
    result = {"coef": {**{f"scale_{p}": a for p, a in zip(cost.CONV_PATHS, coef)}, "per_tile": coef[3], "per_layer": coef[4],
                       "dma_scale": coef[5]},
              "rows": []}
    for label, rows in (("fit", fit_rows), ("held-out", held_rows)):
        errs = []
        for r in rows:
            fitted = float(np.dot(coef, features(r)))
            e_raw = r["est_cycles"] / r["measured_cycles"] - 1
            e_fit = fitted / r["measured_cycles"] - 1
            errs.append(abs(e_fit))
            result["rows"].append({**r, "set": label, "fitted_cycles": fitted, "err_estimate": e_raw, "err_fitted": e_fit})
            print(f"{label:<9}{r['graph']:<36}{r['layer']:<10}{r['measured_cycles']:>11,.0f}{r['est_cycles']:>11,.0f}"
                  f"{e_raw:>+8.0%}{fitted:>11,.0f}{e_fit:>+8.0%}")
        print(f"{label}: fitted model |error| mean {np.mean(errs):.0%}, max {np.max(errs):.0%} "
              f"over {len(rows)} conv layers")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.write:
        print(f"wrote cost_fit into {write_fit(coef, len(fit_rows))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
