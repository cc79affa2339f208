"""Instructions the gap8_runtime kernels retire on the FCNN's layer shapes (rv32 under QEMU).

Builds tests/kernel_harness/bench_layers.c with the kernels and the rv32 runtime
(riscv64-unknown-elf-gcc, d2d_deploy.runtime_build.RV32_CFLAGS: -O3 -march=rv32imac), runs it under
qemu-system-riscv32 -icount shift=0, where minstret is an exact instruction count, and reports
per layer (each layer one full-layer tile, 1 core, random data whose outputs clamp to 0 as
after a ReLU -- 44-80% of them, reported per layer; a clamped output costs 3 instructions more
than an in-range one; kernel only, no DMA):
instructions, MACs, instructions per MAC, and per frame. Data first (JSON, --json PATH), then a
table on stdout.

    .venv/bin/python bench/bench_kernels.py [--json bench_kernels.json] [--cflags "-DXYZ"]
"""
from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from d2d_deploy import runtime_build

HARNESS = Path(__file__).resolve().parent.parent / "tests" / "kernel_harness"
CC = "riscv64-unknown-elf-gcc"


def build(workdir: Path, extra_cflags: list[str]) -> Path:
    exe = workdir / "bench_layers.elf"
    inc = [f"-I{d}" for d in runtime_build.runtime_include_dirs()]
    srcs = [str(p) for p in runtime_build.runtime_sources("rv32")] + [str(HARNESS / "bench_layers.c")]
    cmd = [CC, *runtime_build.RV32_CFLAGS, *extra_cflags, *inc, *srcs, *runtime_build.RV32_LINK_FLAGS, "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        sys.exit(f"error: the rv32 benchmark does not build:\n{res.stderr}")
    return exe


def run(exe: Path) -> list[dict]:
    res = subprocess.run([*runtime_build.QEMU_RV32, str(exe)], capture_output=True, text=True, timeout=600,
                         stdin=subprocess.DEVNULL)
    text = res.stdout + res.stderr  # semihosting output lands on QEMU's stderr when not a tty
    if res.returncode != 0 or "done" not in text:
        sys.exit(f"error: the rv32 benchmark failed (exit {res.returncode}):\n{text[-2000:]}")
    layers = []
    for line in text.splitlines():
        f = line.split()
        if f and f[0] == "layer":
            macs, instr = int(f[4]), int(f[6])
            row = {"layer": f[1], "kernel": f[2], "macs": macs, "instructions": instr,
                   "instr_per_mac": round(instr / macs, 3) if macs else None, "check": f[8]}
            if len(f) > 10:
                row["outputs_clamped_low_pct"] = int(f[10])
            layers.append(row)
    return layers


def report(layers: list[dict], cflags: list[str]) -> dict:
    macs = sum(x["macs"] for x in layers)
    instr = sum(x["instructions"] for x in layers)
    conv_instr = sum(x["instructions"] for x in layers if x["macs"])
    return {"target": "rv32imac under qemu-system-riscv32 -icount shift=0 (minstret)",
            "cflags": runtime_build.RV32_CFLAGS + cflags, "layers": layers,
            "frame": {"macs": macs, "instructions": instr, "instr_per_mac_conv_layers": round(conv_instr / macs, 3),
                      "instr_per_mac_incl_decode": round(instr / macs, 3)}}


def render(data: dict) -> str:
    rows = [f"{'layer':8} {'kernel':22} {'MACs':>10} {'instructions':>13} {'instr/MAC':>9} {'at 0':>5}"]
    for x in data["layers"]:
        per = f"{x['instr_per_mac']:9.3f}" if x["instr_per_mac"] is not None else f"{'-':>9}"
        low = f"{x['outputs_clamped_low_pct']:4d}%" if "outputs_clamped_low_pct" in x else f"{'-':>5}"
        rows.append(f"{x['layer']:8} {x['kernel']:22} {x['macs']:>10,} {x['instructions']:>13,} {per} {low}")
    fr = data["frame"]
    rows.append(f"{'frame':8} {'':22} {fr['macs']:>10,} {fr['instructions']:>13,} {fr['instr_per_mac_conv_layers']:9.3f}"
                f"  (conv layers; {fr['instr_per_mac_incl_decode']:.3f} with decode)")
    rows.append(f"flags: {' '.join(data['cflags'])}")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the results as JSON to this file")
    ap.add_argument("--cflags", default="", help="extra compiler flags (quoted string)")
    args = ap.parse_args()
    for tool in (CC, runtime_build.QEMU_RV32[0]):
        if shutil.which(tool) is None:
            sys.exit(f"error: {tool} not found (run `make setup`)")
    extra = shlex.split(args.cflags)
    with tempfile.TemporaryDirectory(prefix="d2d_bench_") as tmp:
        data = report(run(build(Path(tmp), extra)), extra)
    if args.json:
        args.json.write_text(json.dumps(data, indent=2) + "\n")
    print(render(data))


if __name__ == "__main__":
    main()
