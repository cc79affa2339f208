"""L3 planning time and the L3 estimate of a network over L2 (issue 12 goals: the Frontnet plans
with L3 in <= 2 s and is estimated at <= 2.5 Mcycles/frame on 8 cores, L3 traffic included).

Usage: python bench/bench_l3.py [model.q.onnx] [--l2 BYTES ...] [--repeat N]
Without a model it plans the Frontnet's shapes (tests/test_planner_l3.py::frontnet_graph).
Cycle figures are ESTIMATES of the GAP8 cost model (planner/cost.py, l3_cost.py).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from d2d_deploy.errors import BudgetError
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", help="integer ONNX (default: the Frontnet's shapes)")
    parser.add_argument("--l2", action="append", default=None, help="L2 size override(s), e.g. 400KiB")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement (best is shown)")
    args = parser.parse_args()
    if args.model:
        from d2d_deploy.onnx_io import read_onnx

        graph = read_onnx(args.model)
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
        from test_planner_l3 import frontnet_graph

        graph = frontnet_graph()
    for l2 in args.l2 or [None]:
        target = load_target("gap8", {"l2": l2})
        best = float("inf")
        try:
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                plan = plan_network(graph, target)
                best = min(best, time.perf_counter() - t0)
        except BudgetError as exc:
            print(f"{graph.name}, L2 {target['l2']['total_bytes']:,} B: error: {exc}")
            continue
        streamed = [lp.name for lp in plan.layers if lp.params_home == "l3"]
        spilled = [b.name for b in plan.l3_buffers if b.kind == "activation"]
        exposed = sum(lp.l3_est.get("exposed_cycles", 0) for lp in plan.layers)
        bound = [f"{lp.name} +{lp.l3_est['exposed_cycles']:,}" for lp in plan.layers if lp.l3_est and not lp.l3_est["hidden"]]
        print(f"{graph.name}, L2 {target['l2']['total_bytes']:,} B: planned in {best:.3f} s; L2 {plan.l2_used:,} B, "
              f"L3 {plan.l3_used:,} B (params image {plan.l3_image_bytes:,} B, {len(streamed)} layers streamed, "
              f"{len(spilled)} tensors spilled); ESTIMATE {plan.est['cycles_per_frame']:,} cycles/frame "
              f"({exposed:,} of them L3-exposed; L3-bound: {', '.join(bound) or 'none'})")


if __name__ == "__main__":
    main()
