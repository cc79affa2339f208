"""Planning time per layer and per network (the planner must plan a layer in well under 1 s).

Usage: python bench/bench_plan.py [model.q.onnx] [--repeat N]
Without a model it plans tests/random_graphs.py fcnn_like_graph(0) (the FCNN's shapes), under the
default L1 tile budget and forced tiling (8 KiB, 4 KiB), double-buffered and not.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from d2d_deploy.planner.plan import plan_layer, plan_network
from d2d_deploy.targets import load_target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", help="integer ONNX (default: the FCNN-like test graph)")
    parser.add_argument("--repeat", type=int, default=5, help="runs per measurement (best is shown)")
    args = parser.parse_args()
    if args.model:
        from d2d_deploy.onnx_io import read_onnx

        graph = read_onnx(args.model)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test graphs
        from random_graphs import fcnn_like_graph

        graph = fcnn_like_graph(0)
    for overrides in ({}, {"l1": "8k"}, {"l1": "4k"}, {"double_buffer": False}):
        target = load_target("gap8", overrides)
        label = ", ".join(f"{k}={v}" for k, v in overrides.items()) or "default"
        print(f"{graph.name} on gap8 ({label}, L1 tile budget {target['l1']['tile_budget_bytes']:,} B)")
        for layer in graph.layers:
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                lp = plan_layer(graph, layer, target)
                best = min(best, time.perf_counter() - t0)
            print(f"  {layer.name:<12} {best * 1e3:8.2f} ms  tile {'x'.join(map(str, lp.tile_shape)):>10}"
                  f"  {len(lp.tiles):>5,} tiles  {lp.l1.total:>7,} B L1  {lp.est['cycles']:>10,} est. cycles")
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            plan = plan_network(graph, target)
            best = min(best, time.perf_counter() - t0)
        print(f"  network      {best * 1e3:8.2f} ms  {plan.est['cycles_per_frame']:,} est. cycles/frame, "
              f"L2 {plan.l2_used:,} B (lower bound {plan.l2_lower_bound:,} B)")


if __name__ == "__main__":
    main()
