"""Benchmark of the synthetic renderer: frames/s of d2d_drone.data.render_frames on one core.

Prints JSON first, then one line of text. Wall-clock frames/s depends on what else runs on
the machine; frames per CPU-second (process time) is the steadier figure. The renderer keeps
BLAS on one thread itself (data/blas_threads.py).

    .venv/bin/python bench/bench_synth.py [--n 2048] [--repeats 3]
"""
from __future__ import annotations

import argparse
import json
import time

from d2d_drone.data import render_frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2048, help="frames per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    render_frames(64, args.seed, progress=False)  # warm-up: imports, cached blur matrices
    runs = []
    for k in range(args.repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        render_frames(args.n, args.seed + k, progress=False)
        runs.append({"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu})
    best_wall = min(r["wall_s"] for r in runs)
    best_cpu = min(r["cpu_s"] for r in runs)
    result = {"frames": args.n, "repeats": args.repeats, "runs": runs,
              "frames_per_s_wall": round(args.n / best_wall, 1), "frames_per_cpu_s": round(args.n / best_cpu, 1)}
    print(json.dumps(result, indent=2))
    print(f"render_frames: {result['frames_per_s_wall']} frames/s wall-clock, "
          f"{result['frames_per_cpu_s']} frames per CPU-second ({args.n} frames, best of {args.repeats})")


if __name__ == "__main__":
    main()
