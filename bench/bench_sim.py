"""Speed of the numpy simulator and of the planner on a large layer (printed, not asserted).

    .venv/bin/python bench/bench_sim.py [--frames 64] [--repeat 3]

Prints the wall time of sim.simulate on a batch of the FCNN's shapes (tests/random_graphs.py
fcnn_like_graph(0)) and of plan_layer on one 3x3 conv 320x320x16 -> 64 channels (the planner's
largest search grid among the test shapes), best of --repeat runs.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from d2d_deploy import sim
from d2d_deploy.planner.plan import plan_layer
from d2d_deploy.targets import load_target

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test graphs
from planner_graphs import GraphBuilder  # noqa: E402
from random_graphs import fcnn_like_graph  # noqa: E402


def best_of(repeat: int, fn) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=64, help="frames in the simulated batch")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement (best is shown)")
    args = parser.parse_args()
    graph = fcnn_like_graph(seed=0)
    images = np.random.default_rng(0).integers(0, 256, (args.frames, 160, 160, 1)).astype(np.uint8)
    seconds = best_of(args.repeat, lambda: sim.simulate(graph, images))
    print(f"sim.simulate {graph.name}, {args.frames} frames: {seconds:.2f} s ({seconds / args.frames * 1e3:.1f} ms/frame)")
    g = GraphBuilder("large", (320, 320, 16))
    g.conv("c", "input", 64)
    large = g.build()
    target = load_target("gap8", {})
    seconds = best_of(args.repeat, lambda: plan_layer(large, large.layer("c"), target))
    print(f"plan_layer conv3x3 320x320x16 -> 64: {seconds * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
