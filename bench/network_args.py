"""The command line the FCNN benchmarks share (bench_rv32.py, bench_gvsoc.py): which graph
(--model or the FCNN-like random graph), its plan for the gap8 target with the overrides
--l1 / --cores / --no-double-buffer, and --frames uniform random frames (seed 0)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test graphs
import random_graphs as testing  # noqa: E402
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target
from d2d_deploy.verify import load_frames


def network_arguments(description: str, pulp_nn: bool = False):
    """(args, graph, plan, images) from the command line (pulp_nn: also --pulp-nn)."""
    ap = argparse.ArgumentParser(description=description)
    if pulp_nn:
        ap.add_argument("--pulp-nn", action="store_true", help="also run PULP-NN on the same layer tiles")
    ap.add_argument("--model", help="integer ONNX (default: the FCNN-like random graph)")
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--l1", default=None, help="L1 tile budget (bytes, 8k, ...)")
    ap.add_argument("--cores", type=int, default=None)
    ap.add_argument("--no-double-buffer", action="store_true")
    ap.add_argument("--json", help="write the summary as JSON")
    args = ap.parse_args()
    if args.model:
        from d2d_deploy.onnx_io import read_onnx

        graph = read_onnx(args.model)
    else:
        graph = testing.fcnn_like_graph(seed=0)
    overrides = {"l1": args.l1, "cores": args.cores, "double_buffer": False if args.no_double_buffer else None}
    plan = plan_network(graph, load_target("gap8", overrides))
    return args, graph, plan, load_frames(graph, args.frames, seed=0)
