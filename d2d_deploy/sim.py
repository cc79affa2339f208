"""The numpy integer simulator: the golden reference semantics of an IntGraph.

`simulate(graph, images)` executes every layer exactly as d2d_deploy/ir.py states it, in
int64, vectorized over a batch of frames (a loop over the kernel taps only), and returns
every tensor of the graph. Every quantity the int32 C code would hold (accumulator,
kappa * acc, the sums of the requantization) is checked against the int32 range; a value
outside it raises Int32OverflowError naming the layer. Onnxruntime and the C backends are
compared against this module, so it is written plainly: clarity over cleverness.

Arrays here are int64, layout [N, H, W, C] (batch first, then the tensor's HWC); linear
outputs are [N, 1, 1, C]; the decode output is [N, 4] = (u_q8, v_q8, d_mm, led_u8).
"""
from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from d2d_deploy.errors import DataError, ModelError
from d2d_deploy.ir import DTYPE_RANGE, IntGraph, Layer, conv_out_size

INT32_LIMIT = 2**31  # every int32 intermediate must satisfy |v| < INT32_LIMIT


class Int32OverflowError(ModelError):
    """An int32 intermediate of a layer would overflow on these inputs: the model breaks its int32
    bound (a model error, exit 2; the reader refuses such models before they get here)."""

    def __init__(self, layer: str, quantity: str, max_abs: int):
        self.layer, self.quantity, self.max_abs = layer, quantity, max_abs
        super().__init__(f"layer '{layer}': |{quantity}| reaches {max_abs} >= 2^31 (int32 overflow): the model "
                         f"breaks its int32 bound")


def check_int32(layer: str, quantity: str, values: np.ndarray) -> None:
    """Raise Int32OverflowError if any element of `values` falls outside |v| < 2^31."""
    if values.size == 0:
        return
    max_abs = int(np.max(np.abs(values)))
    if max_abs >= INT32_LIMIT:
        raise Int32OverflowError(layer, quantity, max_abs)


def requantize(acc, kappa, lambda_, shift: int, lo: int, hi: int, layer: str = "requantize") -> np.ndarray:
    """y = clamp((kappa * acc + lambda_) >> shift, lo, hi), per channel along the last axis.

    `>>` on int64 is the arithmetic shift, i.e. floor division by 2^shift (also for negatives).
    """
    acc = np.asarray(acc, dtype=np.int64)
    check_int32(layer, "acc", acc)
    scaled = np.asarray(kappa, dtype=np.int64) * acc
    check_int32(layer, "kappa*acc", scaled)
    t = scaled + np.asarray(lambda_, dtype=np.int64)
    check_int32(layer, "kappa*acc + lambda", t)
    return np.clip(t >> shift, lo, hi)


def pad_hw(x: np.ndarray, pad: tuple[int, int, int, int], value: int) -> np.ndarray:
    """Pad the H and W axes of [N, H, W, C] by (top, left, bottom, right) with `value`."""
    top, left, bottom, right = pad
    return np.pad(x, ((0, 0), (top, bottom), (left, right), (0, 0)), constant_values=value)


def window_taps(x: np.ndarray, kernel, stride, pad, pad_value: int) -> Iterator[tuple[int, int, np.ndarray]]:
    """For each kernel tap (i, j): the [N, Ho, Wo, C] view x_padded[n, oh*sh + i, ow*sw + j, c]."""
    kh, kw = kernel
    sh, sw = stride
    ho = conv_out_size(x.shape[1], kh, sh, pad[0], pad[2])
    wo = conv_out_size(x.shape[2], kw, sw, pad[1], pad[3])
    xp = pad_hw(x, pad, pad_value)
    for i in range(kh):
        for j in range(kw):
            yield i, j, xp[:, i : i + sh * (ho - 1) + 1 : sh, j : j + sw * (wo - 1) + 1 : sw, :]


def conv_acc(x: np.ndarray, weight: np.ndarray, kernel, stride, pad) -> np.ndarray:
    """Standard conv accumulator; weight [Cout][kh][kw][Cin]; zero padding."""
    w = np.asarray(weight, dtype=np.int64)
    acc = None
    for i, j, view in window_taps(x, kernel, stride, pad, 0):
        term = np.tensordot(view, w[:, i, j, :], axes=([3], [1]))  # [N, Ho, Wo, Cout]
        acc = term if acc is None else acc + term
    return acc


def dwconv_acc(x: np.ndarray, weight: np.ndarray, kernel, stride, pad) -> np.ndarray:
    """Depthwise conv accumulator; weight [C][kh][kw]; zero padding."""
    w = np.asarray(weight, dtype=np.int64)
    acc = None
    for i, j, view in window_taps(x, kernel, stride, pad, 0):
        term = view * w[:, i, j]
        acc = term if acc is None else acc + term
    return acc


def window_sum(x: np.ndarray, kernel, stride, pad) -> np.ndarray:
    """Average-pool accumulator: window sum with zero padding counted (count_include_pad)."""
    acc = None
    for _, _, view in window_taps(x, kernel, stride, pad, 0):
        acc = view.copy() if acc is None else acc + view
    return acc


def window_max(x: np.ndarray, kernel, stride, pad, pad_value: int) -> np.ndarray:
    """Max pool; the padding is the input dtype's minimum, so it never wins over real data."""
    out = None
    for _, _, view in window_taps(x, kernel, stride, pad, pad_value):
        out = view.copy() if out is None else np.maximum(out, view)
    return out


def linear_acc(x: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """acc[n, co] = sum_k x_flat[n, k] * w[co, k], x flattened in HWC order -> [N, 1, 1, Cout]."""
    n = x.shape[0]
    flat = x.reshape(n, -1)
    acc = flat @ np.asarray(weight, dtype=np.int64).T
    return acc.reshape(n, 1, 1, -1)


def add_requant(x0: np.ndarray, x1: np.ndarray, layer: Layer) -> np.ndarray:
    """y = clamp((kappa * x0 + kappa2 * x1 + lambda) >> shift, lo, hi), every partial sum int32-checked."""
    name = layer.name
    a = np.int64(layer.kappa[0]) * x0
    check_int32(name, "kappa*x0", a)
    b = np.int64(layer.kappa2[0]) * x1
    check_int32(name, "kappa2*x1", b)
    s = a + b
    check_int32(name, "kappa*x0 + kappa2*x1", s)
    t = s + np.int64(layer.lambda_[0])
    check_int32(name, "kappa*x0 + kappa2*x1 + lambda", t)
    return np.clip(t >> layer.shift, layer.out_lo, layer.out_hi)


def decode(x: np.ndarray, lut: np.ndarray, d_max_mm: int, cell_px: int) -> np.ndarray:
    """The FCNN decode of int8 maps [N, H, W, 3] -> [N, 4] (u_q8, v_q8, d_mm, led_u8), see ir.py."""
    n, h, w, _ = x.shape
    tables = np.asarray(lut, dtype=np.int64)
    p = tables[0][x[..., 0] + 128]  # [N, H, W]
    d = tables[1][x[..., 1] + 128]
    led = tables[2][x[..., 2] + 128]
    # cell centre in half pixels: 2 * (cell_px * k + (cell_px - 1) / 2)
    col = 2 * cell_px * np.arange(w, dtype=np.int64) + cell_px - 1
    row = 2 * cell_px * np.arange(h, dtype=np.int64) + cell_px - 1
    empty = p.sum(axis=(1, 2)) == 0
    p = np.where(empty[:, None, None], 1, p)  # S == 0: uniform weights (ir.py)
    s = p.sum(axis=(1, 2))
    sum_u = (p * col[None, None, :]).sum(axis=(1, 2))
    sum_v = (p * row[None, :, None]).sum(axis=(1, 2))
    sum_d = (p * d).sum(axis=(1, 2))
    sum_led = (p * led).sum(axis=(1, 2))
    return np.stack([sum_u * 128 // s, sum_v * 128 // s, sum_d * d_max_mm // (255 * s), sum_led // s], axis=1)


def run_layer(layer: Layer, inputs: list[np.ndarray], graph: IntGraph) -> np.ndarray:
    """One layer on int64 [N, ...] inputs -> its int64 output."""
    x = inputs[0]
    op = layer.op
    if op == "conv":
        acc = conv_acc(x, layer.weight, layer.kernel, layer.stride, layer.pad)
    elif op == "dwconv":
        acc = dwconv_acc(x, layer.weight, layer.kernel, layer.stride, layer.pad)
    elif op == "avgpool":
        acc = window_sum(x, layer.kernel, layer.stride, layer.pad)
    elif op == "linear":
        acc = linear_acc(x, layer.weight)
    elif op == "maxpool":
        pad_value = DTYPE_RANGE[graph.tensor(layer.inputs[0]).dtype][0]
        return window_max(x, layer.kernel, layer.stride, layer.pad, pad_value)
    elif op == "add":
        return add_requant(x, inputs[1], layer)
    elif op == "decode":
        out = decode(x, layer.lut, int(layer.attrs["d_max_mm"]), int(layer.attrs["cell_px"]))
        check_int32(layer.name, "decode output", out)
        return out
    else:
        raise ValueError(f"layer '{layer.name}': unknown op '{op}'")
    return requantize(acc, layer.kappa, layer.lambda_, layer.shift, layer.out_lo, layer.out_hi, layer=layer.name)


def as_batch(graph: IntGraph, images) -> np.ndarray:
    """Check images against the graph input (uint8 values, [N,H,W,C] or [H,W,C]) -> int64 [N,H,W,C]."""
    images = np.asarray(images)
    shape = tuple(graph.tensor(graph.input).shape)
    if images.ndim == len(shape):
        images = images[None]
    if tuple(images.shape[1:]) != shape:
        raise DataError(f"images have shape {tuple(images.shape)}; graph '{graph.name}' expects [N, {', '.join(map(str, shape))}] (N, H, W, C)")
    if images.dtype.kind not in "ui" or (images.size and (images.min() < 0 or images.max() > 255)):
        raise DataError(f"images must be uint8 values 0..255 (got dtype {images.dtype})")
    return images.astype(np.int64)


def simulate(graph: IntGraph, images) -> dict[str, np.ndarray]:
    """Run the graph on uint8 images [N,H,W,C] (or [H,W,C]); return every tensor, input included.

    Each result is int64 with a leading batch axis: [N, H, W, C] for activations, [N, 4] for decode.
    """
    values = {graph.input: as_batch(graph, images)}
    n = values[graph.input].shape[0]
    for layer in graph.layers:
        out = run_layer(layer, [values[name] for name in layer.inputs], graph)
        expected_shape = (n, *graph.tensor(layer.output).shape)
        if out.shape != expected_shape:
            raise ValueError(f"layer '{layer.name}': computed shape {out.shape[1:]}, tensor '{layer.output}' says {expected_shape[1:]}")
        values[layer.output] = out
    return values
