"""The Python face of gap8_runtime: which kernel runs a layer, its scratch memory, how to build.

`kernel_function` is the one rule mapping a layer to its C function (codegen emits that name;
gap8_runtime/include/d2d_kernels.h documents the same rule). `scratch_bytes` is what the
planner budgets on top of a layer's tile buffers: 0 for every kernel, because the
convolutions read the input tile in place (direct convolution over the HWC window rows, no
im2col copy) and pooling, add, linear and decode need no work memory.
`runtime_sources`, RV32_CFLAGS / RV32_LINK_FLAGS and QEMU_RV32 are how the kernel tests and
benchmarks build and run the runtime (the generated projects' Makefiles use the same flags).
"""
from __future__ import annotations

from pathlib import Path

from d2d_deploy.errors import UnsupportedError

RUNTIME_DIR = Path(__file__).resolve().parent / "gap8_runtime"
# backends/ sub-directories each backend compiles (host and rv32 share the sequential emulation)
BACKEND_DIRS = {"host": ("common", "host"), "rv32": ("common", "rv32"), "pmsis": ("pmsis",)}



def _gap8_dma_counters() -> int:
    from d2d_deploy.targets import load_target

    return int(load_target("gap8")["dma"]["max_outstanding_transfers"])


# what every compile of the runtime needs (d2d_runtime.h: the DMA's transfer counters); generated
# projects get the same define from their target
RUNTIME_DEFINES = [f"-DD2D_DMA_MAX_OUTSTANDING={_gap8_dma_counters()}"]
# compile flags (also needed, once, on the link command: -march/-mabi/--specs)
RV32_CFLAGS = ["-march=rv32imac", "-mabi=ilp32", "--specs=picolibc.specs", "-O3", "-std=c99", "-Wall",
               "-Wextra", "-Werror", *RUNTIME_DEFINES]
# link-only additions: picolibc's semihosting crt0 (argv, stdio, files and exit code through
# QEMU), code at 0x80000000 and RAM in the rest of QEMU virt's 128 MiB
RV32_LINK_FLAGS = ["--oslib=semihost", "--crt0=semihost", "-Wl,--defsym=__flash=0x80000000",
                   "-Wl,--defsym=__flash_size=0x00800000", "-Wl,--defsym=__ram=0x80800000",
                   "-Wl,--defsym=__ram_size=0x07800000"]
QEMU_RV32 = ["qemu-system-riscv32", "-machine", "virt", "-nographic", "-bios", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0", "-kernel"]


def runtime_sources(backend: str) -> list[Path]:
    """The C files of the kernels plus one runtime backend ("host", "rv32" or "pmsis")."""
    files = sorted((RUNTIME_DIR / "src").glob("*.c"))
    for d in BACKEND_DIRS[backend]:
        files += sorted((RUNTIME_DIR / "backends" / d).glob("*.c"))
    return files


def runtime_include_dirs() -> list[Path]:
    """-I directories: the public headers and the kernels' private one."""
    return [RUNTIME_DIR / "include", RUNTIME_DIR / "src"]


TYPE_SUFFIX = {"uint8": "u8", "int8": "s8"}


def _suffix(dtype: str, layer: str) -> str:
    if dtype not in TYPE_SUFFIX:
        raise UnsupportedError(f"layer {layer}: input dtype {dtype!r} has no kernel (uint8 or int8 only)")
    return TYPE_SUFFIX[dtype]


def kernel_function(op: str, kernel: tuple[int, int], in_c: int, in_dtypes: list[str], layer: str = "?") -> str:
    """C function name of the kernel for one layer (in_dtypes: the dtype of each input tensor)."""
    t = _suffix(in_dtypes[0], layer)
    if op == "conv":
        if tuple(kernel) == (1, 1):
            return f"d2d_conv1x1_{t}_s8"
        if in_c == 1:
            return f"d2d_conv2d_c1_{t}_s8"
        return f"d2d_conv2d_{t}_s8"
    if op == "dwconv":
        return f"d2d_dwconv2d_{t}_s8"
    if op in ("maxpool", "avgpool"):
        return f"d2d_{op}_{t}"
    if op == "add":
        return f"d2d_add_{t}_{_suffix(in_dtypes[1], layer)}"
    if op == "linear":
        return f"d2d_linear_{t}_s8"
    if op == "decode":
        if t != "s8":
            raise UnsupportedError(f"layer {layer}: decode needs int8 maps, got {in_dtypes[0]}")
        return "d2d_decode_s8"
    raise UnsupportedError(f"layer {layer}: op {op!r} has no kernel")


def scratch_bytes(op: str, kernel: tuple[int, int], in_c: int, n_cores: int) -> int:
    """Scratch bytes for one layer's kernel call: 0 for every op (see the module docstring)."""
    return 0
