"""The FCNN on GVSoC gap8_revc: measured cluster cycles per layer and per frame, and the goals.

Generates the project for an FCNN graph (default: tests/random_graphs.py fcnn_like_graph, random
int8 weights; or --model model.q.onnx), builds it bare metal (runtime/backends/gvsoc, Debian's
riscv64-unknown-elf-gcc, Xpulp through .insn), runs N frames on GVSoC (8 cores, the cluster
DMA) and prints the per-layer table of `verify --backend gvsoc` plus the issue's goals, each
with its measured value (the 3x3 convs' MAC/cycle goal also with the cycles it allows each such
layer next to the instructions its busiest core retires). Outputs are checked against the simulator (a wrong fast program is
no benchmark). All figures: GVSoC gap8_revc, a model of the chip, not silicon.

    .venv/bin/python bench/bench_gvsoc.py [--model m.q.onnx] [--frames 2] [--l1 49748] [--cores 8] [--json out.json] [--pulp-nn]

--pulp-nn also runs PULP-NN's kernels on one planned tile of each uint8 conv layer
(bench/pulpnn_compare.py; PULP-NN from ../shared/third_party/pulp-nn or $D2D_SHARED).
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from d2d_deploy.verify import gvsoc as verify_gvsoc
from d2d_deploy.codegen.emit import generate
from d2d_deploy.codegen.project import write_project
from d2d_deploy.verify import verify_backend
import pulpnn_compare
from network_args import network_arguments

GOALS = (  # (what, key in the summary, comparison, value)
    ("cycles per frame, 8 cores, DMA included", "cycles_per_frame", "<=", 1.1e6),
    ("3x3 conv with C_in >= 8, each layer: MAC/cycle", "conv3x3_cin8_min_mac_per_cycle", ">=", 16.0),
    ("conv1 (C_in 1, 3x3): MAC/cycle", "conv1_mac_per_cycle", ">=", 6.0),
)


CONV3X3_GOAL = GOALS[1][3]  # MAC/cycle


def goal_figures(graph, summary: dict) -> dict:
    by_name = {e["name"]: e for e in summary["layers"]}
    conv3 = [by_name[layer.name] for layer in graph.layers
             if layer.op == "conv" and tuple(layer.kernel) == (3, 3) and graph.in_shape(layer)[2] >= 8]
    conv1 = [by_name[layer.name]["mac_per_cycle"] for layer in graph.layers
             if layer.op == "conv" and tuple(layer.kernel) == (3, 3) and graph.in_shape(layer)[2] == 1]
    # what the 3x3 goal allows each such layer, next to what its busiest core retires alone
    budget = [{"layer": e["name"], "cycles_allowed": e["macs"] / CONV3X3_GOAL, "busiest_core_instr": e["core_instr_max"]}
              for e in conv3]
    return {"cycles_per_frame": summary["cycles_per_frame"],
            "conv3x3_cin8_min_mac_per_cycle": min(e["mac_per_cycle"] for e in conv3) if conv3 else None,
            "conv3x3_cin8_instruction_budget": budget,
            "conv1_mac_per_cycle": conv1[0] if conv1 else None}


def main() -> int:
    args, graph, plan, images = network_arguments(__doc__.splitlines()[0], pulp_nn=True)
    with tempfile.TemporaryDirectory(prefix="bench_gvsoc_") as tmp:
        project = Path(tmp) / "project"
        write_project(project, generate(graph, plan))
        verify_gvsoc.build(project)
        options = {"build": str(project)}
        t0 = time.monotonic()
        outputs = verify_gvsoc.run_gvsoc(graph, images, options)
        wall = time.monotonic() - t0
        peer = pulpnn_compare.run(project, graph, plan) if args.pulp_nn else None
    report = verify_backend(graph, images, outputs)
    summary = options["backend_data"]["gvsoc"]
    summary["bit_exact"] = report.ok
    summary["goals"] = goal_figures(graph, summary)
    summary["run_wall_s"] = wall
    print(f"{graph.name}: {len(graph.layers)} layers, {plan.target['cores']} core(s), "
          f"L1 tile budget {plan.target['l1']['tile_budget_bytes']:,} B, "
          f"{'double' if plan.target['double_buffer'] else 'single'}-buffered")
    for line in verify_gvsoc.render_perf(summary):
        print(line)
    print(f"bit-exact vs simulator on {args.frames} frame(s): {'yes' if report.ok else 'NO'}; "
          f"GVSoC run {wall:.1f} s wall")
    print("goals (GVSoC gap8_revc):")
    for what, key, op, want in GOALS:
        got = summary["goals"][key]
        met = got is not None and (got <= want if op == "<=" else got >= want)
        print(f"  {what}: {got:,.2f} (goal {op} {want:,g}): {'met' if met else 'NOT met'}" if got is not None
              else f"  {what}: no such layer")
        if key == "conv3x3_cin8_min_mac_per_cycle":
            for b in summary["goals"]["conv3x3_cin8_instruction_budget"]:
                print(f"    {b['layer']}: {want:g} MAC/cycle allows {b['cycles_allowed']:,.0f} cycles; its busiest core "
                      f"retires {b['busiest_core_instr']:,.0f} instructions ({b['busiest_core_instr'] / b['cycles_allowed']:.1%})")
    if peer is not None:
        summary["pulp_nn"] = peer
        for line in pulpnn_compare.render(peer):
            print(line)
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    return 0 if report.ok and all(r["ours_exact"] for r in peer or []) else 1


if __name__ == "__main__":
    sys.exit(main())
