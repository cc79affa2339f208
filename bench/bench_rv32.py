"""The FCNN on RV32 under QEMU: retired instructions per layer, per MAC and per frame.

Generates the full project for an FCNN graph (default: tests/random_graphs.py fcnn_like_graph,
random int8 weights; or --model model.q.onnx), builds it for rv32 (riscv64-unknown-elf-gcc
-march=rv32imac -mabi=ilp32 -O3), runs N frames under qemu-system-riscv32 -icount shift=0 and
prints, from minstret: each layer's kernel instructions (inside the compute forks), the DMA
emulation (memcpy) and the tile-loop overhead, per MAC and per frame, plus the ELF sections.
The outputs are checked against the simulator too (a wrong fast program is no benchmark).

    .venv/bin/python bench/bench_rv32.py [--model m.q.onnx] [--frames 2] [--l1 36700] [--cores 8] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the test graphs
import random_graphs as testing  # noqa: E402
from d2d_deploy.codegen import build as cbuild
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.planner.plan import plan_network
from d2d_deploy.targets import load_target
from d2d_deploy.verify import load_frames, verify_backend
from d2d_deploy.verify.c_backends import perf_summary, render_perf


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    images = load_frames(graph, args.frames, seed=0)
    with tempfile.TemporaryDirectory(prefix="bench_rv32_") as tmp:
        project = Path(tmp) / "project"
        write_project(project, generate(graph, plan))
        result = cbuild.run(project, "rv32", graph, images)
        summary = perf_summary(graph, result.perf, cbuild.section_sizes(project))
    report = verify_backend(graph, images, result.outputs)
    summary["bit_exact"] = report.ok
    summary["target"] = {"cores": plan.target["cores"], "double_buffer": plan.target["double_buffer"],
                         "l1_tile_budget_bytes": plan.target["l1"]["tile_budget_bytes"]}
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{graph.name}: {len(graph.layers)} layers, {plan.target['cores']} core(s) emulated in turn, "
          f"L1 tile budget {plan.target['l1']['tile_budget_bytes']:,} B, "
          f"{'double' if plan.target['double_buffer'] else 'single'}-buffered")
    print("\n".join(render_perf(summary)))
    print(f"bit-exact vs simulator on {args.frames} frame(s): {'yes' if report.ok else 'NO'}")
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())
