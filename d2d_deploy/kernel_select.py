"""The kernel-selection rule: which gap8_runtime kernel runs a layer, and its scratch memory.

`kernel_function` is the one rule mapping a layer to its C function (codegen emits that name;
gap8_runtime/include/d2d_kernels.h documents the same rule). `pads_input` says which conv
layers have a padded tile's input landed in L1 with room for its padding, which is then zeroed
before the kernel runs (the tile loop's DMA and d2d_zero_pad_hwc in a fork of its own; the kernel
reads it as an unpadded tile, so no window is clipped and the border code, about 3.6x slower per
pixel and 2.5 KB of the 4 KiB instruction cache, never runs: GVSoC gap8_revc, the FCNN's
conv2-conv4 spent 18-20 % of their cycles on the 5-19 % of their pixels that are border
pixels); their input buffer is the largest tile's padded window, (th - 1) * sh + kh rows of
(tw - 1) * sw + kw pixels (planner/l1.py). `scratch_bytes` is what the planner budgets on top
of a layer's tile buffers: decode's per-core sums (one d2d_decode_sums_t per core, which the
last core adds up), 0 for every other kernel: the convolutions read the input tile in place
(direct convolution over the HWC window rows, no im2col copy) and pooling, add and linear need
no work memory.
How the runtime is located and built: d2d_deploy/runtime_build.py.
"""
from __future__ import annotations

from d2d_deploy.errors import UnsupportedError

TYPE_SUFFIX = {"uint8": "u8", "int8": "s8"}
DECODE_SUMS_BYTES = 56  # sizeof(d2d_decode_sums_t), d2d_kernels.h: 7 int64 (tests/test_kernels.py compiles the check)
# + 4: the sums are int64 and an L1 buffer is only 4-byte aligned; the decode wrapper
# (templates/c/d2d_exec.c) rounds the scratch pointer up to 8 bytes.
DECODE_SUMS_ALIGN_SLACK = 4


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


def pads_input(op: str, kernel: tuple[int, int], in_c: int, pad: tuple[int, int, int, int]) -> bool:
    """Conv layers with padding whose input rows are whole words (d2d_zero_pad_hwc stores words)."""
    return op == "conv" and tuple(kernel) != (1, 1) and in_c % 4 == 0 and any(pad)


def tile_lands_padded(layer, in_c: int, tile_pad) -> bool:
    """A tile of this layer lands its input in L1 in the padded layout: the layer pads its input
    and the tile has padding (templates/c/d2d_exec.c land_side_padded, d2d_layer_t.lands_padded)."""
    return pads_input(layer.op, layer.kernel, in_c, layer.pad) and any(tile_pad)


def scratch_bytes(op: str, n_cores: int) -> int:
    """Scratch bytes for one layer's kernel call (see the module docstring)."""
    if op == "decode":
        return n_cores * DECODE_SUMS_BYTES + DECODE_SUMS_ALIGN_SLACK
    return 0
