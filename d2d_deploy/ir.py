"""The integer graph: the one data structure every stage after `quantize` works on.

The quantizer produces an IntGraph; the ONNX writer encodes it, the ONNX reader rebuilds
it (bit-identical), the numpy simulator executes it, the planner tiles it and codegen emits
C for it. The integer semantics are stated once, here (see also docs/DESIGN.md):

Tensors (activations) are batch-1, layout HWC (channels innermost), dtype uint8 or int8,
zero point 0; real value = q * scale. Linear outputs are 1x1xC tensors.

Requantization of an int32 accumulator `acc` for output channel c (conv, linear, avgpool):
    t = kappa[c] * acc + lambda_[c]          (exact; the quantizer proved |t| < 2^31)
    y = clamp(t >> shift, out_lo, out_hi)    (arithmetic shift = floor division by 2^shift)
lambda_ already contains the bias, folded BatchNorm and the rounding term 1 << (shift-1).
ReLU is out_lo = 0. (out_lo, out_hi) lie within the output dtype; the quantizer's ReLU6
caps the calibrated range at 6 instead (6.0 is code 255), so its out_hi stays 255.

Ops (Layer.op) and their accumulators:
  conv      acc[oh,ow,co] = sum_{i,j,ci} x[oh*sh+i-pt, ow*sw+j-pl, ci] * w[co,i,j,ci]
            zero padding; weight int8 [Cout][kh][kw][Cin].
  dwconv    depthwise: acc[oh,ow,c] = sum_{i,j} x[oh*sh+i-pt, ow*sw+j-pl, c] * w[c,i,j]
            weight int8 [C][kh][kw].
  linear    acc[co] = sum_k x_flat[k] * w[co,k]; x_flat is the input in HWC order,
            weight int8 [Cout][H*W*Cin] (already permuted to HWC order).
  avgpool   acc[oh,ow,c] = sum over the kh x kw window of x (zero padding counted, i.e.
            count_include_pad), then requantized; kappa/lambda_ are per channel.
            Global average pooling is avgpool with kernel = input H x W.
  maxpool   y = max over the window; padding never wins (it is the dtype minimum);
            no requantization (output scale = input scale, same dtype).
  add       t[c] = kappa[0] * x0 + kappa2[0] * x1 + lambda_[0]; y = clamp(t >> shift):
            kappa, kappa2, lambda_ are length-1 arrays (one per layer).
  decode    the FCNN head: input int8 [H][W][3] maps; uint8 lookup tables lut[k][q + 128]
            (k = 0 position, 1 depth, 2 LED; 255 * sigmoid); output int32 [4]:
              P = lut0[x[..,0]], D = lut1[x[..,1]], L = lut2[x[..,2]], S = sum(P)
              u_q8   = (sum_ij P[i,j] * (16*j + 7)) * 128 // S      (pixels * 256)
              v_q8   = (sum_ij P[i,j] * (16*i + 7)) * 128 // S      (pixels * 256)
              d_mm   = (sum_ij P * D) * d_max_mm // (255 * S)       (millimetres)
              led_u8 = (sum_ij P * L) // S                          (probability * 255)
            with all sums in int64. If S == 0 (no cell has any position weight), P is taken
            as 1 in every cell: the estimate falls back to the map centre, the mean depth
            and the mean LED instead of (0, 0), which would be the worst possible guess. The cell pitch
            (8 px for a 160/20 map) is `attrs["cell_px"]`; the formulas above are for 8:
            generally coordinate = cell_px * (k + 0.5) - 0.5, i.e. (2*cell_px*k + cell_px - 1)/2.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

OPS = ("conv", "dwconv", "linear", "avgpool", "maxpool", "add", "decode")
WINDOW_OPS = ("conv", "dwconv", "avgpool", "maxpool")  # a kh x kw window with stride and padding
KAPPA_LAMBDA_OPS = ("conv", "dwconv", "linear", "avgpool")  # per-channel int32 kappa and lambda
KAPPA_LAMBDA_BYTES_PER_CHANNEL = 8  # int32 kappa + int32 lambda
DTYPE_RANGE = {"uint8": (0, 255), "int8": (-128, 127)}


@dataclass
class TensorInfo:
    """An activation tensor: shape (H, W, C), dtype 'uint8' | 'int8' (decode: 'int32', (4,))."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    scale: float  # real value of one LSB (informational after quantization)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * (4 if self.dtype == "int32" else 1)


@dataclass
class Layer:
    """One integer layer. Fields unused by an op are None / empty.

    attrs by op:
      conv/dwconv: kernel (kh, kw), stride (sh, sw), pad (top, left, bottom, right)
      avgpool/maxpool: kernel, stride, pad
      linear, add: none
      decode: d_max_mm (int), cell_px (int)
    """

    name: str  # readable, from the torch module path, e.g. "backbone.conv3"
    op: str
    inputs: list[str]  # tensor names
    output: str  # tensor name
    attrs: dict[str, Any] = field(default_factory=dict)
    weight: np.ndarray | None = None  # int8, layout per op (see module docstring)
    kappa: np.ndarray | None = None  # int32 [Cout] (add: [1])
    kappa2: np.ndarray | None = None  # int32 [1], add only (scale of the second input)
    lambda_: np.ndarray | None = None  # int32 [Cout] (add: [1]); includes rounding term
    shift: int = 0
    out_lo: int = 0
    out_hi: int = 255
    lut: np.ndarray | None = None  # decode only: uint8 [3][256], index q + 128

    @property
    def kernel(self) -> tuple[int, int]:
        return tuple(self.attrs.get("kernel", (1, 1)))

    @property
    def stride(self) -> tuple[int, int]:
        return tuple(self.attrs.get("stride", (1, 1)))

    @property
    def pad(self) -> tuple[int, int, int, int]:
        return tuple(self.attrs.get("pad", (0, 0, 0, 0)))


@dataclass
class IntGraph:
    """A batch-1 integer network: tensors by name, layers in execution (topological) order."""

    name: str
    input: str  # the uint8 image tensor, shape (H, W, C)
    outputs: list[str]
    tensors: dict[str, TensorInfo]
    layers: list[Layer]
    meta: dict[str, Any] = field(default_factory=dict)  # input_scale, decode constants, ...

    def tensor(self, name: str) -> TensorInfo:
        return self.tensors[name]

    def layer(self, name: str) -> Layer:
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise KeyError(name)

    def in_shape(self, layer: Layer, k: int = 0) -> tuple[int, ...]:
        return self.tensors[layer.inputs[k]].shape

    def out_shape(self, layer: Layer) -> tuple[int, ...]:
        return self.tensors[layer.output].shape

    def to_onnx(self, path) -> None:
        from d2d_deploy.onnx_io import write_onnx

        write_onnx(self, path)


def conv_out_size(n: int, k: int, s: int, p0: int, p1: int) -> int:
    """Output length of a conv/pool along one axis (floor mode)."""
    return (n + p0 + p1 - k) // s + 1


def weights_per_channel(op: str, kernel: tuple[int, int], in_shape: tuple[int, int, int]) -> int:
    """int8 weights (so bytes) of one output channel, which are also the MACs of one output element:
    conv kh*kw*C_in, dwconv kh*kw, linear H*W*C_in (in_shape HWC); 0 for the other ops."""
    kh, kw = kernel
    h, w, c = in_shape
    return {"conv": kh * kw * c, "dwconv": kh * kw, "linear": h * w * c}.get(op, 0)


def layer_macs(graph: IntGraph, layer: Layer) -> int:
    """Multiply-accumulates of one layer (pool/add: 0; decode: 0)."""
    per_output = weights_per_channel(layer.op, layer.kernel, tuple(graph.in_shape(layer)))
    return int(np.prod(graph.out_shape(layer))) * per_output if per_output else 0
