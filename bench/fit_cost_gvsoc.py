"""Fit the cost model's ESTIMATE of conv layers to GVSoC gap8_revc measurements; held-out error.

Runs a fitting set of graphs (FCNN-shaped at other sizes/widths, and tests/random_graphs.py
kinds) on GVSoC through `verify --backend gvsoc`'s code path, and fits, over their conv
layers, measured cycles = a * estimated compute cycles (general conv kernel) + a1 * estimated
compute cycles (single-input-channel kernel) + b * tiles + c, by least squares on the relative
error (each row divided by its measurement, so small layers count as much as big ones). The
estimate's DMA is left out: double buffering hides it, as measured (DMA wait of verify). Then it prints, for the conv layers of held-out graphs (the FCNN's
own shapes among them), the raw estimate's error and the fitted model's error. It does NOT
rewrite planner/cost.py: changing its constants changes tile choices (hence generated
projects); the fitted terms are printed for that change.

    .venv/bin/python bench/fit_cost_gvsoc.py [--json fit.json]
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
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.planner.report import build_report
from d2d_deploy.targets import load_target
from d2d_deploy.verify import load_frames, verify_backend

FIT = [("fcnn 96px w0.5", lambda: testing.fcnn_like_graph(seed=1, input_size=96, width=0.5)),
       ("fcnn 128px w1.5", lambda: testing.fcnn_like_graph(seed=2, input_size=128, width=1.5)),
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
    est = {e["name"]: e for e in build_report(graph, plan)["layers"]}
    rows = []
    c1 = {layer.name: graph.in_shape(layer)[2] == 1 for layer in graph.layers}
    for m in options["backend_data"]["gvsoc"]["layers"]:
        if m["op"] == "conv":
            e = est[m["name"]]
            rows.append({"graph": name, "layer": m["name"], "c1": c1[m["name"]], "est_cycles": e["est_cycles"],
                         "est_compute_cycles": e["est_compute_cycles"], "tiles": e["n_tiles"],
                         "measured_cycles": m["cycles"]})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the fit and the per-layer rows as JSON")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fit_cost_") as tmp:
        fit_rows = [r for name, make in FIT for r in measure(name, make(), Path(tmp))]
        held_rows = [r for name, make in HELD_OUT for r in measure(name, make(), Path(tmp))]
    def features(r):
        return [0.0 if r["c1"] else r["est_compute_cycles"], r["est_compute_cycles"] if r["c1"] else 0.0, r["tiles"], 1.0]

    x = np.array([features(r) for r in fit_rows])
    y = np.array([r["measured_cycles"] for r in fit_rows])
    coef, *_ = np.linalg.lstsq(x / y[:, None], np.ones_like(y), rcond=None)
    print(f"fitted on {len(fit_rows)} conv layers of: {', '.join(n for n, _ in FIT)}")
    print(f"GVSoC gap8_revc cycles = {coef[0]:.3f} x ESTIMATE compute cycles (general conv) + {coef[1]:.3f} x "
          f"ESTIMATE compute cycles (C_in 1 conv) + {coef[2]:,.0f} x tiles + {coef[3]:,.0f}")
    print(f"{'set':<9}{'graph':<36}{'layer':<10}{'measured':>11}{'estimate':>11}{'err':>8}{'fitted':>11}{'err':>8}")
    result = {"coef": {"compute": coef[0], "compute_c1": coef[1], "per_tile": coef[2], "per_layer": coef[3]}, "rows": []}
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
