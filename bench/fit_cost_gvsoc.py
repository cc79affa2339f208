"""Fit the cost model's ESTIMATE to GVSoC gap8_revc measurements; held-out error.

Runs fitting sets of graphs (FCNN-shaped at other sizes/widths, and tests/random_graphs.py
kinds, some planned with a small L1 so that every kernel path has layers of many tiles) on
GVSoC through `verify --backend gvsoc`'s code path. Over the conv layers of FIT it fits measured
cycles = a[path] * kernel-model compute cycles + b[path] * tiles + c + d * exposed DMA cycles
+ e * clipped-window items (planner/cost.py clipped_window_items), one scale and one cost per tile per kernel path (planner/cost.py conv_path: plane, simd, scalar); over the
other layers of FIT and OP_FIT (dwconv, pools, add, linear, decode) measured - d * exposed DMA
= a[op] * kernel-model compute cycles + b' * tiles + c', one scale per op. Least squares (no
coefficient below 0) on the relative error (each row divided by its measurement, so small
layers count as much as big ones). The exposed DMA is what the planner's estimate leaves
exposed (its first load and last store per layer, or DMA-bound tiles) at the target's assumed
dma.* rates; d multiplies every layer's DMA cycles in the planner (cost.calibration), so the
fit is the estimate the planner then makes. Then it prints, for the layers of held-out graphs
(the FCNN's own shapes among them), the planner's estimate and the fitted model's error.

With --write it stores the fit as targets/gap8.json's "cost_fit" (planner/cost.py calibration
applies it to every layer). That changes the planner's tile choices, so the graphs are planned
with the calibration in force when measured: rerun after writing until the fit is stable (each
run plans with the fit the previous one wrote).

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

SMALL_L1 = {"l1": 12000}  # the tile budget of the fitting graphs that need many tiles (bytes)
FIT = [("fcnn 96px w0.5", lambda: testing.fcnn_like_graph(seed=1, input_size=96, width=0.5), {}),
       ("fcnn 128px w1.5", lambda: testing.fcnn_like_graph(seed=2, input_size=128, width=1.5), {}),
       ("fcnn 144px w1", lambda: testing.fcnn_like_graph(seed=3, input_size=144, width=1.0), {}),
       ("conv3x3_s1", lambda: testing.random_graph("conv3x3_s1", seed=11), {}),
       ("conv3x3_s2", lambda: testing.random_graph("conv3x3_s2", seed=12), {}),
       ("pointwise", lambda: testing.random_graph("pointwise", seed=13), {})]
# Many-tile layers for every path whatever the calibration's tile choices: the scalar path's
# layers above all take one tile, and with few tiles a path's cost per tile and its scale trade
# off (fits planned with each other's tiles alternated between them).
FIT += [("fcnn 96px w0.5 l1 12k", lambda: testing.fcnn_like_graph(seed=5, input_size=96, width=0.5), SMALL_L1)]
FIT += [(f"{kind} l1 12k", lambda kind=kind: testing.random_graph(kind, seed=30), SMALL_L1)
        for kind in ("pointwise", "conv3x3_s1", "dwconv", "add")]
OP_FIT = [(kind, lambda kind=kind, seed=seed: testing.random_graph(kind, seed=seed), {})  # their conv layers are not used
          for kind, seed in (("dwconv", 16), ("maxpool", 17), ("avgpool", 18), ("global_avgpool", 19),
                             ("add", 20), ("linear", 21), ("decode", 22))]
# The same planned at a 4 kB tile budget (3-6 tiles a layer), so that the op fit sees layers of
# several tiles whatever the calibration plans at the default L1: with one-tile layers only, a
# cost per tile and a cost per layer trade off, and successive fits alternated between the two.
OP_FIT += [(f"{kind} l1 4k", lambda kind=kind: testing.random_graph(kind, seed=31), {"l1": 4000})
           for kind in ("maxpool", "avgpool", "linear")]
HELD_OUT = [("fcnn 160px w1 (the FCNN's shapes)", lambda: testing.fcnn_like_graph(seed=0), {}),
            ("conv5x5", lambda: testing.random_graph("conv5x5", seed=14), {}),
            ("int8_act", lambda: testing.random_graph("int8_act", seed=15), {})]


def measure(name: str, graph, tmp: Path, overrides: dict) -> list[dict]:
    """Per layer: estimate (compute, total), exposed DMA, tiles, GVSoC cycles (overrides: load_target's)."""
    plan = plan_network(graph, load_target("gap8", overrides))
    project = tmp / name.replace(" ", "_").replace("(", "").replace(")", "").replace("'", "")
    write_project(project, generate(graph, plan))
    images = load_frames(graph, 1, seed=0)
    options = {"build": str(project)}
    outputs = verify_gvsoc.run_gvsoc(graph, images, options)
    if not verify_backend(graph, images, outputs).ok:
        raise SystemExit(f"{name}: GVSoC output differs from the simulator")
    rows = []
    for m in options["backend_data"]["gvsoc"]["layers"]:
        lp, geom = plan.layer(m["name"]), layer_geometry(graph, graph.layer(m["name"]))
        fit = cost.calibration(geom, plan.target)
        rows.append({"graph": name, "layer": m["name"], "op": m["op"],  # exposed DMA at the target's dma.* rates
                     "dma_exposed_cycles": (lp.est["cycles"] - lp.est["compute_cycles"] - fit["per_layer_cycles"])
                     / fit["dma_scale"],
                     "path": cost.conv_path(geom) if m["op"] == "conv" else m["op"],
                     "est_cycles": lp.est["cycles"], "model_compute_cycles": lp.est["model_compute_cycles"],
                     "clipped_items": cost.clipped_window_items(geom),
                     "tiles": len(lp.tiles), "measured_cycles": m["cycles"], "fork_cycles": m["fork_cycles"],
                     "dma_wait_cycles": m["dma_wait_cycles"]})
    return rows


def write_fit(conv: np.ndarray, ops: np.ndarray, n_conv: int, n_ops: int) -> Path:
    """Store the fit as targets/gap8.json's last field, "cost_fit" (the rest of the file kept as written)."""
    path = Path(targets.__file__).with_name("gap8.json")
    text = path.read_text()
    if "cost_fit" in json.loads(text):  # it is the last field: cut it off
        text = text[:text.index('"cost_fit"')].rstrip().rstrip(",") + "\n}"
    fit = {"source": f"bench/fit_cost_gvsoc.py --write: least squares on {n_conv} conv layers ({', '.join(n for n, _, _ in FIT)}) "
                     f"and {n_ops} other layers (those graphs' and {', '.join(n for n, _, _ in OP_FIT)}) measured on GVSoC "
                     "gap8_revc; held-out error printed by the same script",
           "conv_scale": {p: round(float(a), 3) for p, a in zip(cost.CONV_PATHS, conv)},
           "conv_per_tile_cycles": {p: int(round(float(b))) for p, b in zip(cost.CONV_PATHS, conv[3:6])},
           "conv_per_layer_cycles": int(round(float(conv[6]))), "conv_border_cycles": round(float(conv[8]), 1),
           "op_scale": {op: round(float(a), 3) for op, a in zip(cost.OTHER_OPS, ops)},
           "op_per_tile_cycles": int(round(float(ops[-2]))), "op_per_layer_cycles": int(round(float(ops[-1]))),
           "dma_scale": round(float(conv[7]), 3)}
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


def conv_features(r: dict) -> list[float]:
    return ([r["model_compute_cycles"] * (r["path"] == p) for p in cost.CONV_PATHS]
            + [r["tiles"] * (r["path"] == p) for p in cost.CONV_PATHS] + [1.0, r["dma_exposed_cycles"], r["clipped_items"]])


def op_features(r: dict) -> list[float]:
    return [r["model_compute_cycles"] * (r["op"] == op) for op in cost.OTHER_OPS] + [r["tiles"], 1.0]


def relative_fit(rows: list[dict], features, target) -> np.ndarray:
    x = np.array([features(r) for r in rows])
    measured = np.array([r["measured_cycles"] for r in rows])
    return fit_nonnegative(x / measured[:, None], np.array([target(r) for r in rows]) / measured)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the fit and the per-layer rows as JSON")
    ap.add_argument("--write", action="store_true", help="store the fit as targets/gap8.json's cost_fit")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fit_cost_") as tmp:
        fit_rows = [r for name, make, over in FIT for r in measure(name, make(), Path(tmp), over)]
        op_fit_rows = [r for name, make, over in OP_FIT for r in measure(name, make(), Path(tmp), over) if r["op"] != "conv"]
        held_rows = [r for name, make, over in HELD_OUT for r in measure(name, make(), Path(tmp), over)]
    conv_rows = [r for r in fit_rows if r["op"] == "conv"]
    other_rows = [r for r in fit_rows if r["op"] != "conv"] + op_fit_rows
    missing = set(cost.OTHER_OPS) - {r["op"] for r in other_rows}
    if missing:
        raise SystemExit(f"the fitting set has no layer of op(s) {sorted(missing)}")
    conv = relative_fit(conv_rows, conv_features, lambda r: r["measured_cycles"])
    dma_scale = conv[7]
    ops = relative_fit(other_rows, op_features, lambda r: r["measured_cycles"] - dma_scale * r["dma_exposed_cycles"])

    def fitted(r: dict) -> float:
        if r["op"] == "conv":
            return float(np.dot(conv, conv_features(r)))
        return float(np.dot(ops, op_features(r))) + dma_scale * r["dma_exposed_cycles"]

    print(f"fitted on {len(conv_rows)} conv layers of: {', '.join(n for n, _, _ in FIT)}")
    scales = " / ".join(f"{p} {a:.3f}" for p, a in zip(cost.CONV_PATHS, conv))
    tiles = " / ".join(f"{p} {b:,.0f}" for p, b in zip(cost.CONV_PATHS, conv[3:6]))
    print(f"GVSoC gap8_revc cycles = [{scales}] x kernel-model compute cycles (by conv path) + "
          f"[{tiles}] x tiles (by conv path) + {conv[6]:,.0f} + {dma_scale:.3f} x exposed DMA cycles "
          f"(at the target's dma.* rates) + {conv[8]:.1f} x clipped-window items (pixel x 4-channel group)")
    print(f"and on {len(other_rows)} other layers of those graphs and of: {', '.join(n for n, _, _ in OP_FIT)}")
    op_scales = " / ".join(f"{op} {a:.3f}" for op, a in zip(cost.OTHER_OPS, ops))
    print(f"GVSoC gap8_revc cycles = [{op_scales}] x kernel-model compute cycles (by op) + "
          f"{ops[-2]:,.0f} x tiles + {ops[-1]:,.0f} + {dma_scale:.3f} x exposed DMA cycles")
    print(f"planned with {'the cost_fit in force' if 'cost_fit' in load_target('gap8') else 'no cost_fit'}; "
          "est = the planner's ESTIMATE of the layer")
    print(f"{'set':<9}{'graph':<36}{'layer':<12}{'op':<9}{'measured':>11}{'estimate':>11}{'err':>8}{'fitted':>11}{'err':>8}")
    result = {"conv_coef": {**{f"scale_{p}": a for p, a in zip(cost.CONV_PATHS, conv)},
                            **{f"per_tile_{p}": b for p, b in zip(cost.CONV_PATHS, conv[3:6])},
                            "per_layer": conv[6], "dma_scale": dma_scale, "per_clipped_item": conv[8]},
              "op_coef": {**{f"scale_{op}": a for op, a in zip(cost.OTHER_OPS, ops)}, "per_tile": ops[-2],
                          "per_layer": ops[-1]},
              "rows": []}
    for label, rows in (("fit", conv_rows + other_rows), ("held-out", held_rows)):
        errs = {"conv": [], "other": []}
        for r in rows:
            e_raw = r["est_cycles"] / r["measured_cycles"] - 1
            e_fit = fitted(r) / r["measured_cycles"] - 1
            errs["conv" if r["op"] == "conv" else "other"].append(abs(e_fit))
            result["rows"].append({**r, "set": label, "fitted_cycles": fitted(r), "err_estimate": e_raw, "err_fitted": e_fit})
            print(f"{label:<9}{r['graph']:<36}{r['layer']:<12}{r['op']:<9}{r['measured_cycles']:>11,.0f}"
                  f"{r['est_cycles']:>11,.0f}{e_raw:>+8.0%}{fitted(r):>11,.0f}{e_fit:>+8.0%}")
        for kind, e in errs.items():
            print(f"{label}: fitted model |error| mean {np.mean(e):.0%}, max {np.max(e):.0%} over {len(e)} "
                  f"{'conv' if kind == 'conv' else 'other'} layers")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.write:
        print(f"wrote cost_fit into {write_fit(conv, ops, len(conv_rows), len(other_rows))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
