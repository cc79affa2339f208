"""The `host` and `rv32` verify backends: run the generated C project, return every layer's output.

Registered into d2d_deploy.verify's BACKENDS at import. Each takes options["build"] (the
directory `d2d-deploy codegen` wrote), checks it was generated from this graph, builds it
(host: gcc -O2 with ASan+UBSan; rv32: riscv64-unknown-elf-gcc -O3, picolibc semihost), runs
the frames and returns {tensor: int64 [N, ...]} for the shared comparison.

rv32 also measures: per layer the retired instructions (minstret under QEMU -icount, exact)
of the whole layer, of the kernels alone and of the DMA emulation (memcpy), per MAC, and the
ELF's .text/.rodata/.data/.bss. They accumulate over the chunks of one verify run in
options["backend_data"] (JSON-able) and options["backend_report"] (text lines).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from d2d_deploy.codegen import build as cbuild
from d2d_deploy.errors import D2DError
from d2d_deploy.ir import IntGraph, layer_macs
from d2d_deploy.verify import register_backend


def _project(options: dict) -> Path:
    project = options.get("build")
    if not project:
        raise D2DError("the host and rv32 backends need --build DIR (a project written by `d2d-deploy codegen`)")
    return Path(project)


def run_c(backend: str, graph: IntGraph, images: np.ndarray, options: dict) -> dict[str, np.ndarray]:
    project = _project(options)
    cbuild.check_project(project, graph)
    result = cbuild.run(project, backend, graph, images)
    if backend == "rv32":
        _accumulate_perf(project, graph, result.perf, options)
    return result.outputs


def perf_summary(graph: IntGraph, perf: np.ndarray, sizes: dict[str, int] | None) -> dict:
    """Per-layer instruction counts (mean per frame) and per MAC, from perf [N, L, 3]."""
    mean = perf.astype(np.float64).mean(axis=0)
    layers = []
    for i, layer in enumerate(graph.layers):
        total, kernel, dma = (float(v) for v in mean[i])
        macs = layer_macs(graph, layer)
        layers.append({"name": layer.name, "op": layer.op, "macs": macs, "instr_total": total,
                       "instr_kernel": kernel, "instr_dma": dma, "instr_loop": total - kernel - dma,
                       "kernel_instr_per_mac": kernel / macs if macs else None,
                       "total_instr_per_mac": total / macs if macs else None})
    macs = sum(entry["macs"] for entry in layers)
    kernel = sum(entry["instr_kernel"] for entry in layers)
    total = sum(entry["instr_total"] for entry in layers)
    dma = sum(entry["instr_dma"] for entry in layers)
    return {"frames": int(perf.shape[0]), "layers": layers, "macs": macs, "instr_per_frame": total,
            "kernel_instr_per_frame": kernel, "dma_instr_per_frame": dma,
            "kernel_instr_per_mac": kernel / macs if macs else None, "sizes_bytes": sizes}


def render_perf(summary: dict) -> list[str]:
    lines = [f"rv32 instructions (minstret, mean of {summary['frames']} frame(s)):",
             f"{'layer':<16}{'MAC':>12}{'kernel instr':>15}{'instr/MAC':>11}{'DMA (memcpy)':>14}{'loop':>10}{'total':>14}"]
    for e in summary["layers"]:
        per_mac = f"{e['kernel_instr_per_mac']:.2f}" if e["kernel_instr_per_mac"] is not None else "-"
        lines.append(f"{e['name']:<16}{e['macs']:>12,}{e['instr_kernel']:>15,.0f}{per_mac:>11}{e['instr_dma']:>14,.0f}"
                     f"{e['instr_loop']:>10,.0f}{e['instr_total']:>14,.0f}")
    per_mac = summary["kernel_instr_per_mac"]
    lines.append(f"{'frame':<16}{summary['macs']:>12,}{summary['kernel_instr_per_frame']:>15,.0f}"
                 f"{(f'{per_mac:.2f}' if per_mac else '-'):>11}{summary['dma_instr_per_frame']:>14,.0f}"
                 f"{'':>10}{summary['instr_per_frame']:>14,.0f}")
    for what, label in (("project", "rv32 objects of the project"), ("elf", "rv32 ELF incl. picolibc")):
        s = (summary["sizes_bytes"] or {}).get(what)
        if s:
            lines.append(f"{label}: .text {s['text']:,} B, .rodata {s['rodata']:,} B, .data {s['data']:,} B, "
                         f".bss {s['bss']:,} B")
    return lines


def _accumulate_perf(project: Path, graph: IntGraph, perf: np.ndarray, options: dict) -> None:
    runs = options.setdefault("_rv32_perf", [])
    runs.append(perf)
    sizes = cbuild.section_sizes(project)
    summary = perf_summary(graph, np.concatenate(runs), sizes)
    options["backend_data"] = {"rv32": summary}
    options["backend_report"] = render_perf(summary)


def run_host(graph: IntGraph, images: np.ndarray, options: dict) -> dict[str, np.ndarray]:
    return run_c("host", graph, images, options)


def run_rv32(graph: IntGraph, images: np.ndarray, options: dict) -> dict[str, np.ndarray]:
    return run_c("rv32", graph, images, options)


register_backend("host", run_host)
register_backend("rv32", run_rv32)
