"""A layer's integer arrays <-> the ONNX initializers that carry them (the two directions side by side).

Initializer names are "<layer>/<what>". As stored: conv weight int8 [Cout, Cin, kh, kw] (ONNX
OIHW; the IR's [Cout][kh][kw][Cin] transposed), dwconv weight int8 [C, 1, kh, kw], linear
weight int8 [Cout, C, H, W] (the IR's [Cout][K], K in HWC order, as the weight of a conv whose
window is the whole input); kappa/lambda int64 [1, C, 1, 1] (add: [1], as is kappa2),
broadcast over NCHW; the decode LUTs as three int64 [256] tables (position, depth, LED), so
Gather yields int64 directly.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from d2d_deploy.ir import Layer
from d2d_deploy.onnx_io.metadata import MetadataError

LUT_NAMES = ("lut_position", "lut_depth", "lut_led")
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def _channel_column(values: np.ndarray, op: str) -> np.ndarray:
    """Per-channel int64 constants shaped to broadcast over the op's ONNX accumulator."""
    values = np.asarray(values, dtype=np.int64)
    if op == "add":
        return values.reshape(1)
    return values.reshape(1, -1, 1, 1)


def parameter_tensors(layer: Layer, in_shape: tuple[int, int, int]) -> dict[str, np.ndarray]:
    """The initializers (name -> array, as stored) of a layer's weight, kappa, kappa2, lambda_, lut.

    in_shape is the layer's (first) input shape (H, W, C): a linear weight is stored per pixel.
    """
    name, op = layer.name, layer.op
    out = {}
    if op == "conv":
        out[f"{name}/weight"] = np.ascontiguousarray(np.asarray(layer.weight, np.int8).transpose(0, 3, 1, 2))
    elif op == "dwconv":
        out[f"{name}/weight"] = np.asarray(layer.weight, np.int8)[:, None, :, :]
    elif op == "linear":
        h, w, c = in_shape
        weight = np.asarray(layer.weight, np.int8).reshape(-1, h, w, c)
        out[f"{name}/weight"] = np.ascontiguousarray(weight.transpose(0, 3, 1, 2))
    if op in ("conv", "dwconv", "linear", "avgpool", "add"):
        out[f"{name}/kappa"] = _channel_column(layer.kappa, op)
        out[f"{name}/lambda"] = _channel_column(layer.lambda_, op)
    if op == "add":
        out[f"{name}/kappa2"] = _channel_column(layer.kappa2, op)
    if op == "decode":
        for k, table in enumerate(LUT_NAMES):
            out[f"{name}/{table}"] = np.asarray(layer.lut[k], dtype=np.int64)
    return out


Getter = Callable[[str, np.dtype, int], np.ndarray]  # (initializer name, dtype, ndim) -> array


def _int32(name: str, array: np.ndarray) -> np.ndarray:
    if array.size and (array.min() < INT32_MIN or array.max() > INT32_MAX):
        raise MetadataError(f"initializer '{name}' has values outside int32")
    return array.reshape(-1).astype(np.int32)


def layer_arrays(name: str, op: str, get: Getter) -> dict[str, np.ndarray]:
    """Inverse of parameter_tensors: the Layer array fields, in the IR's layouts and dtypes."""
    fields = {}
    if op == "conv":
        fields["weight"] = np.ascontiguousarray(get(f"{name}/weight", np.int8, 4).transpose(0, 2, 3, 1))
    elif op == "dwconv":
        stored = get(f"{name}/weight", np.int8, 4)
        if stored.shape[1] != 1:
            raise MetadataError(f"initializer '{name}/weight' has shape {stored.shape}, a depthwise weight is [C, 1, kh, kw]")
        fields["weight"] = np.ascontiguousarray(stored[:, 0])
    elif op == "linear":
        stored = get(f"{name}/weight", np.int8, 4)
        fields["weight"] = np.ascontiguousarray(stored.transpose(0, 2, 3, 1).reshape(stored.shape[0], -1))
    ndim = 1 if op == "add" else 4
    if op in ("conv", "dwconv", "linear", "avgpool", "add"):
        fields["kappa"] = _int32(f"{name}/kappa", get(f"{name}/kappa", np.int64, ndim))
        fields["lambda_"] = _int32(f"{name}/lambda", get(f"{name}/lambda", np.int64, ndim))
    if op == "add":
        fields["kappa2"] = _int32(f"{name}/kappa2", get(f"{name}/kappa2", np.int64, 1))
    if op == "decode":
        tables = [get(f"{name}/{table}", np.int64, 1) for table in LUT_NAMES]
        if any(t.shape != (256,) or t.min() < 0 or t.max() > 255 for t in tables):
            raise MetadataError(f"layer '{name}': the decode LUTs must be 256 entries in 0..255")
        fields["lut"] = np.stack(tables).astype(np.uint8)
    return fields
