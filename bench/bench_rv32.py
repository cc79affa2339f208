"""The FCNN on RV32 under QEMU: retired instructions per layer, per MAC and per frame.

Generates the full project for an FCNN graph (default: tests/random_graphs.py fcnn_like_graph,
random int8 weights; or --model model.q.onnx), builds it for rv32 (riscv64-unknown-elf-gcc
-march=rv32imac -mabi=ilp32 -O3), runs N frames under qemu-system-riscv32 -icount shift=0 and
prints, from minstret: each layer's kernel instructions (inside the compute forks), the DMA
emulation (memcpy) and the tile-loop overhead, per MAC and per frame, plus the ELF sections.
The outputs are checked against the simulator too (a wrong fast program is no benchmark).

    .venv/bin/python bench/bench_rv32.py [--model m.q.onnx] [--frames 2] [--l1 49748] [--cores 8] [--json out.json]
"""
from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

from d2d_deploy.codegen import build as cbuild
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.verify import verify_backend
from d2d_deploy.verify.c_backends import perf_summary, render_perf
from network_args import network_arguments


def main() -> int:
    args, graph, plan, images = network_arguments(__doc__.splitlines()[0])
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
