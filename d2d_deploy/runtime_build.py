"""Where gap8_runtime's C sources are and how they are built: one home for these facts.

`runtime_sources(backend)` / `runtime_include_dirs()` locate the kernels and a runtime backend
(BACKEND_DIRS: the backends/ sub-directories each backend compiles; codegen copies the same
ones into the project). RUNTIME_DEFINES are the -D every build of the runtime needs.
RV32_CFLAGS, RV32_LINK_FLAGS (with RV32_MEMORY, the memory map; RV32_L3_MEMORY for projects
with an L3 image) and
QEMU_RV32 are how the kernel tests, the benchmarks and the generated projects' Makefile.rv32
(through codegen) build and run RV32 code: the same map for all of them.
"""
from __future__ import annotations

from pathlib import Path

RUNTIME_DIR = Path(__file__).resolve().parent / "gap8_runtime"
# backends/ sub-directories each backend compiles (host and rv32 share the sequential emulation)
BACKEND_DIRS = {"host": ("common", "host"), "rv32": ("common", "rv32"), "pmsis": ("pmsis",), "gvsoc": ("gvsoc",)}



def _gap8_dma_counters() -> int:
    from d2d_deploy.targets import load_target

    return int(load_target("gap8")["dma"]["max_outstanding_transfers"])


# what every compile of the runtime outside a generated project needs (d2d_runtime.h: the DMA's
# transfer counters, here the gap8 target's); generated projects get it from their own target
RUNTIME_DEFINES = [f"-DD2D_DMA_MAX_OUTSTANDING={_gap8_dma_counters()}"]
# compile flags (also needed, once, on the link command: -march/-mabi/--specs)
RV32_CFLAGS = ["-march=rv32imac", "-mabi=ilp32", "--specs=picolibc.specs", "-O3", "-std=c99", "-Wall",
               "-Wextra", "-Werror", *RUNTIME_DEFINES]
# QEMU virt's 128 MiB of RAM at 0x80000000, given to picolibc's linker script: code (4 MiB), then data
RV32_MEMORY = {"__flash": 0x80000000, "__flash_size": 0x00400000, "__ram": 0x80400000, "__ram_size": 0x07C00000}


def _defsyms(memory: dict[str, int]) -> list[str]:
    return [f"-Wl,--defsym={symbol}=0x{value:08x}" for symbol, value in memory.items()]


RV32_MEMORY_FLAGS = _defsyms(RV32_MEMORY)
# a project with an L3 image (codegen/l3.py) links it as read-only data: 12 MiB for code + the
# image (up to the 8 MiB of the AI-deck's HyperRAM), then data, where the emulated L3 block
# (d2d_runtime_seq.c, up to 8 MiB) is one heap allocation
RV32_L3_MEMORY = {"__flash": 0x80000000, "__flash_size": 0x00C00000, "__ram": 0x80C00000, "__ram_size": 0x07400000}
RV32_L3_MEMORY_FLAGS = _defsyms(RV32_L3_MEMORY)
# link-only additions: picolibc's semihosting crt0 (argv, stdio, files and exit code through QEMU)
RV32_LINK_FLAGS = ["--oslib=semihost", "--crt0=semihost", *RV32_MEMORY_FLAGS]
QEMU_RV32 = ["qemu-system-riscv32", "-machine", "virt", "-nographic", "-bios", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0", "-kernel"]


def runtime_sources(backend: str) -> list[Path]:
    """The C files of the kernels plus one runtime backend ("host", "rv32", "pmsis" or "gvsoc")."""
    files = sorted((RUNTIME_DIR / "src").glob("*.c"))
    for d in BACKEND_DIRS[backend]:
        files += sorted((RUNTIME_DIR / "backends" / d).glob("*.c"))
    return files


def runtime_include_dirs() -> list[Path]:
    """-I directories: the public headers and the kernels' private one."""
    return [RUNTIME_DIR / "include", RUNTIME_DIR / "src"]
