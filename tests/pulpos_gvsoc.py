"""Build a generated GAP SDK project with PulpOS v1 itself and run it, unmodified, on GVSoC.

The GAP SDK builds PulpOS with GreenWaves' toolchain; Debian's riscv64-unknown-elf binutils
know no Xpulp mnemonics and no `%tiny` relocation, and its GCC none of the `__builtin_pulp_*`
builtins. This module builds PulpOS v1 (gap8/rtos/pulp/pulp-os of the GAP SDK, d2d_deploy/
gap_sdk.py) with that toolchain all the same:
  - C: the SDK's own kernel and driver sources with -DRV_ISA_RV32 (PulpOS's plain-RV32 mode),
    the hal's CSR accesses as inline asm instead of builtins (CORE_PULP_BUILTINS undefined
    after the chip config), and the few builtins still called as functions defined in
    BUILTINS_C (p.elw for the event unit, bit fields, mtvec);
  - assembly: preprocessed, then `rewrite_xpulp` turns each Xpulp instruction into `.insn`
    with the encodings of GVSoC's ISA description (gvsoc/gvsoc/models/cpu/iss/isa_gen/
    isa_riscv_gen.py) and `%tiny(sym)` into `%lo(sym)` (tiny data is linked at the 0-based
    alias, below 2 KiB, where the two are the same address);
  - the project: its own Makefile (RULES_DIR = tests' stand-in for pmsis_rules.mk) with the
    SDK's GAP8 header flags, linked with PulpOS's link.ld for the chip.
Only the drivers the runtime references are built (no camera, SPI, I2C, I2S, HWCE).

Lives in tests/ (it uses tests/gap_sdk_rules). `build(project, work, repo_root)` returns the ELF (built with CRC=1: main.c then prints each
layer output's CRC-32); `run(elf, launcher, work)` runs it with GVSoC's gapy
launcher (the gvsoc build's bin/gvsoc-run, D2D_GVSOC_RUN) and returns what the program printed.
    D2D_GVSOC_RUN=<gvsoc build>/bin/gvsoc-run python tests/pulpos_gvsoc.py PROJECT_DIR WORK_DIR
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from d2d_deploy import gap_sdk
from d2d_deploy.errors import BuildError

CC = "riscv64-unknown-elf-gcc"
CONFIG = "gapuino_v3"  # GVSoC's gap8_revc board
# PulpOS v1's C sources for GAP8 (gap8/rtos/pulp/pulp-os kernel/kernel.mk, drivers/drivers.mk,
# libs/libs.mk as evaluated for gap8_revc), minus the drivers nothing references
C_SOURCES = (
    "kernel/init.c kernel/dev.c kernel/irq.c kernel/debug.c kernel/utils.c kernel/error.c kernel/bridge.c "
    "kernel/conf.c kernel/log.c kernel/mem_slab.c kernel/task.c kernel/thread.c kernel/events.c kernel/alloc.c "
    "kernel/alloc_extern.c kernel/time.c kernel/time_irq.c kernel/periph-v2.c kernel/gap/freq.c kernel/gap/pm.c "
    "kernel/gap/maestro.c kernel/gap/pmu_driver.c kernel/cluster.c kernel/pulpos_emu.c kernel/cluster_call.c "
    "kernel/perf.c kernel/sync_mc.c drivers/pads/pads-v1.c drivers/udma/udma-v2.c drivers/uart/uart.c "
    "drivers/gpio/gpio-v2.c drivers/pwm/pwm.c drivers/pwm/pwm-v1.c drivers/hyper/hyperram-v1.c "
    "drivers_deprecated/uart/uart.c drivers_deprecated/dolphin/rtc.c drivers_deprecated/pads/pads-v1.c "
    "libs/io/io.c libs/io/semihost.c libs/io/fprintf.c libs/io/prf.c libs/io/sprintf.c").split()
ASM_SOURCES = (
    "kernel/riscv/thread.S kernel/riscv/task.S kernel/riscv/rt/crt0.S kernel/riscv/sched.S kernel/riscv/vectors.S "
    "kernel/riscv/udma-v2.S kernel/riscv/udma_spim-v2.S kernel/riscv/soc_event_eu.S drivers/udma/udma-v2_asm.S "
    "drivers/uart/uart_asm.S kernel/riscv/gpio.S kernel/riscv/pe-eu-v3.S drivers/pwm/pwm_asm.S "
    "drivers/hyper/hyperram-v1_asm.S").split()
# PulpOS's own configuration defines (pulp-os Makefile + configs/pulpos.mk for GAP8)
PULPOS_DEFINES = ("-D__GAP8__ -D__RT_USE_IO=1 -D__RT_USE_ASSERT=1 -D__RT_USE_BRIDGE=1 -D__RT_USE_WARNING=1 "
                  "-DPI_LOG_DEFAULT_DYNAMIC_LEVEL=5 -DCONFIG_CHECK_CLUSTER_START=1 -D__RT_CLUSTER_ASM "
                  "-DCONFIG_PADS_ENABLED=1 -D__RT_UDMA_COPY_ASM=1 -D__RT_HYPER_COPY_ASM=1 -D__RT_I2C_COPY_ASM=1 "
                  "-D__RT_SPIM_COPY_ASM=1 -DUART_FLOW_CONTROL_EMU -DRT_CONFIG_GPIO_ENABLED "
                  "-DRT_CONFIG_RTC_ENABLED").split()
NO_BUILTINS_H = "/* after the chip config: the hal's CSR accesses as asm, not PULP builtins */\n#undef CORE_PULP_BUILTINS\n"
BUILTINS_C = r"""/* The GAP toolchain builtins PulpOS v1's C still calls under -DRV_ISA_RV32, as functions. */
#include <stdint.h>
int __builtin_pulp_event_unit_read_fenced(int *base, int offset)
{
    int v;
    int *p = (int *)((char *)base + offset);
    __asm__ volatile(".insn i 0x03, 6, %0, 0(%1)" : "=r"(v) : "r"(p) : "memory"); /* p.elw */
    return v;
}
void IP_WRITE_PTR(unsigned base, unsigned offset, unsigned value) { *(volatile unsigned *)(base + offset) = value; }
int __builtin_pulp_binsert(unsigned x, unsigned notmask, unsigned y, unsigned mask, unsigned off)
{ return (int)((x & notmask) | ((y << off) & mask)); }
int __builtin_pulp_bextract(int x, int size, int off) { return (int)((unsigned)x << (32 - size - off)) >> (32 - size); }
int __builtin_pulp_bextractu(unsigned x, int size, int off) { return (int)((x >> off) & (size >= 32 ? ~0u : (1u << size) - 1)); }
int __builtin_pulp_minsi(int a, int b) { return a < b ? a : b; }
int __builtin_pulp_maxsi(int a, int b) { return a > b ? a : b; }
int __builtin_pulp_CoreCount(void) { return 8; }
int __builtin_fl1(unsigned x) { return 31 - __builtin_clz(x); }
/* only mtvec (0x305) goes through these (rt/implem/utils.h); anything else traps */
unsigned __builtin_pulp_spr_read(unsigned reg)
{
    unsigned v;
    if (reg != 0x305) __asm__ volatile("ebreak");
    __asm__ volatile("csrr %0, 0x305" : "=r"(v));
    return v;
}
void __builtin_pulp_spr_write(unsigned reg, unsigned v)
{
    if (reg != 0x305) __asm__ volatile("ebreak");
    __asm__ volatile("csrw 0x305, %0" : : "r"(v));
}
"""
_REG = r"(?:x\d+|zero|ra|sp|gp|tp|t[0-6]|s\d+|a[0-7])"


def _imm(expr: str) -> int:
    if not re.fullmatch(r"[0-9xXa-fA-F()+\-*<>/ ]+", expr.strip()):
        raise BuildError(f"pulpos: immediate {expr!r} is not a constant expression")
    return int(eval(expr, {"__builtins__": {}}, {}))  # digits and operators only (checked above)


def rewrite_xpulp(line: str) -> str:
    """One line of preprocessed PulpOS assembly with its Xpulp instructions as `.insn`."""
    line = line.replace("%tiny(", "%lo(")
    m = re.match(r"^(\s*)(p\.[a-z0-9.]+)\s+(.*?)\s*$", line)
    if not m:
        return line
    ind, op, args = m.groups()
    a = [x.strip() for x in re.split(r",(?![^()]*\))", args)]
    if op == "p.elw":  # imm rs1 110 rd 0000011
        return f"{ind}.insn i 0x03, 6, {a[0]}, {a[1]}"
    if op in ("p.beqimm", "p.bneimm"):  # SB with imm5 in the rs2 field: 010 / 011, 1100011
        return f"{ind}.insn b 0x63, {2 if op == 'p.beqimm' else 3}, {a[0]}, x{_imm(a[1]) & 31}, {a[2]}"
    if op == "p.mul":
        return f"{ind}mul {', '.join(a)}"
    if op in ("p.bsetr", "p.bclrr", "p.insertr"):  # 1000000 rs2 rs1 f3 rd 0110011
        f3 = {"p.bsetr": 4, "p.bclrr": 3, "p.insertr": 2}[op]
        return f"{ind}.insn r 0x33, {f3}, 0x40, {a[0]}, {a[1]}, {a[2]}"
    if op in ("p.bclr", "p.inserti", "p.extractu") and len(a) == 4:  # 11 Is3 Is2 rs1 f3 rd 0110011
        f3 = {"p.bclr": 3, "p.inserti": 2, "p.extractu": 1}[op]
        return f"{ind}.insn r 0x33, {f3}, {0x60 | _imm(a[2])}, {a[0]}, {a[1]}, x{_imm(a[3])}"
    if op == "p.ff1":  # 0001000 00000 rs1 000 rd 0110011
        return f"{ind}.insn r 0x33, 0, 0x08, {a[0]}, {a[1]}, x0"
    if op == "p.lw":
        rr = re.fullmatch(rf"({_REG})\(({_REG})\)", a[1])
        if rr:  # p.lw rd, rs2(rs1): 0010000 rs2 rs1 111 rd 0000011
            return f"{ind}.insn r 0x03, 7, 0x10, {a[0]}, {rr.group(2)}, {rr.group(1)}"
        if "!" not in a[1]:
            return f"{ind}lw {a[0]}, {a[1]}"
    raise BuildError(f"pulpos: no .insn rewrite for `{line.strip()}`")


def _run(cmd: list[str], cwd: Path | None = None) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        errors = [line for line in (proc.stderr + proc.stdout).splitlines() if "error" in line.lower()]
        raise BuildError(f"pulpos build: {' '.join(cmd[:1] + cmd[-3:])}: {(errors or ['failed'])[0]}")


def _flags(root: Path, work: Path) -> list[str]:
    (work / "no_builtins.h").write_text(NO_BUILTINS_H)
    return gap_sdk.sdk_cflags(root, CONFIG) + ["-include", str(work / "no_builtins.h"), "-Os", "-fno-jump-tables"]


def build_runtime(root: Path, work: Path) -> list[Path]:
    """PulpOS v1's objects for GAP8 (C and rewritten assembly) in work/pulpos."""
    pulpos = root / gap_sdk.PULPOS_DIR
    out = work / "pulpos"
    out.mkdir(parents=True, exist_ok=True)
    cflags = _flags(root, work) + PULPOS_DEFINES + [f"-I{pulpos / 'kernel'}", "-w"]
    (out / "builtins.c").write_text(BUILTINS_C)
    objects = []
    for src in [pulpos / s for s in C_SOURCES] + [out / "builtins.c"]:
        obj = out / (src.relative_to(pulpos if src.is_relative_to(pulpos) else out).as_posix().replace("/", "_") + ".o")
        _run([CC, *cflags, "-c", str(src), "-o", str(obj)])
        objects.append(obj)
    # assembly keeps PulpOS's Xpulp code paths (its RV_ISA_RV32 variant of pe-eu-v3.S does not assemble)
    sflags = [f for f in cflags if f != "-DRV_ISA_RV32"] + ["-DLANGUAGE_ASSEMBLY"]
    for rel in ASM_SOURCES:
        base = out / rel.replace("/", "_")
        pre, rewritten, obj = base.with_suffix(".i"), base.with_suffix(".s"), base.with_suffix(".o")
        _run([CC, *sflags, "-E", "-P", str(pulpos / rel), "-o", str(pre)])
        rewritten.write_text("\n".join(rewrite_xpulp(line) for line in pre.read_text().splitlines()) + "\n")
        _run([CC, "-march=rv32imc_zicsr", "-mabi=ilp32", "-c", str(rewritten), "-o", str(obj)])
        objects.append(obj)
    return objects


def build(project: Path, work: Path, repo_root: Path, xpulp: int = 1, crc: int = 1) -> Path:
    """The project (its Makefile, XPULP=xpulp, CRC=crc) linked with PulpOS v1 for gap8_revc: work/app.elf."""
    root = gap_sdk.sdk_root(repo_root)
    work = Path(work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    runtime = build_runtime(root, work)
    rules = Path(repo_root).resolve() / "tests" / "gap_sdk_rules"
    app = work / "app"
    _run(["make", "-s", "-j2", f"RULES_DIR={rules}", f"XPULP={xpulp}", f"CRC={crc}", f"BUILD={app}",
          "SDK_CFLAGS=" + " ".join(_flags(root, work)), "CHECK_CFLAGS=-Wno-error=unused-function"], cwd=Path(project))
    libgcc = subprocess.run([CC, "-march=rv32imac", "-mabi=ilp32", "-print-libgcc-file-name"],
                            capture_output=True, text=True, check=True).stdout.strip()
    elf = work / "app.elf"
    link_ld = root / gap_sdk.PULPOS_DIR / "rules" / "gap_rev1" / "link.ld"  # GAP8's memory map (gap8_revc has none of its own)
    _run([CC, "-march=rv32imc_zicsr", "-mabi=ilp32", "-nostartfiles", "-nostdlib", "-Wl,--gc-sections",
          "-Wl,--no-warn-rwx-segments", "-T", str(link_ld), *map(str, sorted(app.rglob("*.o"))),
          *map(str, runtime), libgcc, "-o", str(elf)])
    return elf


def run(elf: Path, launcher: Path, work: Path, timeout_s: int = 600) -> str:
    """Run the ELF on GVSoC gap8_revc (ROM boot from the simulated flash); its printed output."""
    work = Path(work).resolve() / "gvsoc"
    work.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run([str(launcher), f"--work-dir={work}", "run", "--image", "--flash", "--exec",
                           f"--binary={elf}"], cwd=work, capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise BuildError(f"GVSoC run of {elf} failed (exit {proc.returncode}): "
                         f"{(proc.stdout + proc.stderr).strip().splitlines()[-1:] or ['no output']}")
    return proc.stdout


def main(argv: list[str]) -> int:
    launcher = os.environ.get("D2D_GVSOC_RUN") or shutil.which("gvsoc-run")
    if len(argv) != 2 or not launcher:
        print("usage: D2D_GVSOC_RUN=<gvsoc build>/bin/gvsoc-run python tests/pulpos_gvsoc.py PROJECT WORK",
              file=sys.stderr)
        return 2
    repo = Path(__file__).resolve().parent.parent  # tests/ is in the repository
    elf = build(Path(argv[0]), Path(argv[1]), repo)
    sys.stdout.write(run(elf, Path(launcher), Path(argv[1])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
