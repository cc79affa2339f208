"""Structural checks of an IntGraph against the IR (d2d_deploy/ir.py) before it is encoded.

`graph_problem(graph)` returns the first inconsistency as one line (or None): unknown op,
dangling tensor, shapes that do not follow from kernel/stride/pad, a parameter of the wrong
shape or outside its integer range, a field an op does not use. The writer refuses such a
graph; the reader reports it as inconsistent metadata. The int32 bound of the values is the
reader's next check (d2d_deploy/proof.py).
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.ir import DTYPE_RANGE, OPS, WINDOW_OPS, IntGraph, Layer, conv_out_size

INT32_RANGE = (-(2**31), 2**31 - 1)
ARRAY_FIELDS = ("weight", "kappa", "kappa2", "lambda_", "lut")
USED_ARRAYS = {
    "conv": {"weight", "kappa", "lambda_"},
    "dwconv": {"weight", "kappa", "lambda_"},
    "linear": {"weight", "kappa", "lambda_"},
    "avgpool": {"kappa", "lambda_"},
    "maxpool": set(),
    "add": {"kappa", "kappa2", "lambda_"},
    "decode": {"lut"},
}


def _int_array_problem(where: str, array, shape: tuple[int, ...], lo: int, hi: int) -> str | None:
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "ui":
        return f"{where} must be an integer numpy array"
    if array.shape != shape:
        return f"{where} has shape {array.shape}, expected {shape}"
    if array.size and (int(array.min()) < lo or int(array.max()) > hi):
        return f"{where} has values in [{int(array.min())}, {int(array.max())}], outside [{lo}, {hi}]"
    return None


def _window_problem(graph: IntGraph, layer: Layer) -> str | None:
    for key, length in (("kernel", 2), ("stride", 2), ("pad", 4)):
        value = layer.attrs.get(key)
        if not isinstance(value, (tuple, list)) or len(value) != length or not all(isinstance(v, (int, np.integer)) for v in value):
            return f"layer '{layer.name}': attrs['{key}'] must be {length} integers, got {value!r}"
    (kh, kw), (sh, sw), (pt, pl, pb, pr) = layer.kernel, layer.stride, layer.pad
    if min(kh, kw, sh, sw) < 1 or min(pt, pl, pb, pr) < 0:
        return f"layer '{layer.name}': kernel/stride must be >= 1 and pad >= 0"
    if layer.op == "maxpool" and (max(pt, pb) >= kh or max(pl, pr) >= kw):
        return f"layer '{layer.name}': maxpool pad must be smaller than the kernel"
    h, w, _ = graph.in_shape(layer)
    expected = (conv_out_size(h, kh, sh, pt, pb), conv_out_size(w, kw, sw, pl, pr))
    if tuple(graph.out_shape(layer)[:2]) != expected:
        return f"layer '{layer.name}': output H x W {graph.out_shape(layer)[:2]} does not follow from input {h}x{w}, kernel, stride, pad ({expected})"
    return None


def _layer_problem(graph: IntGraph, layer: Layer) -> str | None:
    name, op = layer.name, layer.op
    for field in ARRAY_FIELDS:
        if field not in USED_ARRAYS[op] and getattr(layer, field) is not None:
            return f"layer '{name}': {op} does not use {field} (must be None)"
    n_inputs = 2 if op == "add" else 1
    if len(layer.inputs) != n_inputs:
        return f"layer '{name}': {op} takes {n_inputs} input(s), has {len(layer.inputs)}"
    ins = [graph.tensors[t] for t in layer.inputs]
    out = graph.tensors[layer.output]
    if op == "decode":
        if ins[0].dtype != "int8" or len(ins[0].shape) != 3 or ins[0].shape[2] != 3:
            return f"layer '{name}': decode input must be int8 H x W x 3, is {ins[0].dtype} {ins[0].shape}"
        if out.dtype != "int32" or tuple(out.shape) != (4,):
            return f"layer '{name}': decode output must be int32 (4,), is {out.dtype} {out.shape}"
        for key in ("d_max_mm", "cell_px"):
            if not isinstance(layer.attrs.get(key), (int, np.integer)) or layer.attrs[key] < 1:
                return f"layer '{name}': attrs['{key}'] must be a positive integer"
        return _int_array_problem(f"layer '{name}': lut", layer.lut, (3, 256), 0, 255)
    for t in (*ins, out):
        if t.dtype not in DTYPE_RANGE or len(t.shape) != 3:
            return f"layer '{name}': tensor '{t.name}' must be uint8/int8 H x W x C, is {t.dtype} {t.shape}"
    if not all(isinstance(v, (int, np.integer)) for v in (layer.shift, layer.out_lo, layer.out_hi)):
        return f"layer '{name}': shift, out_lo, out_hi must be integers"
    lo_t, hi_t = DTYPE_RANGE[out.dtype]
    if not (lo_t <= layer.out_lo <= layer.out_hi <= hi_t):
        return f"layer '{name}': clamp [{layer.out_lo}, {layer.out_hi}] is not within {out.dtype} [{lo_t}, {hi_t}]"
    if not 0 <= layer.shift <= 31:
        return f"layer '{name}': shift {layer.shift} outside 0..31"
    h, w, cin = ins[0].shape
    cout = out.shape[2]
    if op in WINDOW_OPS and (problem := _window_problem(graph, layer)):
        return problem
    if op in ("dwconv", "avgpool", "maxpool") and cin != cout:
        return f"layer '{name}': {op} keeps the channel count, but {cin} -> {cout}"
    if op == "maxpool":
        if out.dtype != ins[0].dtype or (layer.out_lo, layer.out_hi) != (lo_t, hi_t):
            return f"layer '{name}': maxpool output must keep the input dtype and its full range"
        return None
    if op == "add":
        if not ins[0].shape == ins[1].shape == out.shape:
            return f"layer '{name}': add needs equal shapes, has {ins[0].shape}, {ins[1].shape} -> {out.shape}"
        for field in ("kappa", "kappa2", "lambda_"):
            if problem := _int_array_problem(f"layer '{name}': {field}", getattr(layer, field), (1,), *INT32_RANGE):
                return problem
        return None
    if op == "linear" and tuple(out.shape[:2]) != (1, 1):
        return f"layer '{name}': linear output must be 1 x 1 x C, is {out.shape}"
    weight_shape = {"conv": (cout, *layer.kernel, cin), "dwconv": (cout, *layer.kernel), "linear": (cout, h * w * cin)}
    if op in weight_shape and (problem := _int_array_problem(f"layer '{name}': weight", layer.weight, weight_shape[op], -128, 127)):
        return problem
    for field in ("kappa", "lambda_"):
        if problem := _int_array_problem(f"layer '{name}': {field}", getattr(layer, field), (cout,), *INT32_RANGE):
            return problem
    return None


def graph_problem(graph: IntGraph) -> str | None:
    """The first structural inconsistency of `graph`, as one line, or None if it is valid."""
    for name, info in graph.tensors.items():
        if info.name != name:
            return f"tensor '{name}' is named '{info.name}' in its TensorInfo"
    if graph.input not in graph.tensors:
        return f"input tensor '{graph.input}' is not among the tensors"
    image = graph.tensors[graph.input]
    if image.dtype != "uint8" or len(image.shape) != 3:
        return f"input tensor '{graph.input}' must be uint8 H x W x C, is {image.dtype} {image.shape}"
    defined = {graph.input}
    names = set()
    for layer in graph.layers:
        if layer.op not in OPS:
            return f"layer '{layer.name}': unknown op '{layer.op}' (one of {', '.join(OPS)})"
        if layer.name in names:
            return f"layer name '{layer.name}' is used twice"
        names.add(layer.name)
        for t in layer.inputs:
            if t not in defined:
                return f"layer '{layer.name}': input tensor '{t}' is not produced before it"
        if layer.output not in graph.tensors or layer.output in defined:
            return f"layer '{layer.name}': output tensor '{layer.output}' is unknown or produced twice"
        defined.add(layer.output)
        if problem := _layer_problem(graph, layer):
            return problem
    if set(graph.tensors) != defined:
        return f"tensors {sorted(set(graph.tensors) - defined)} are produced by no layer"
    if not graph.outputs or any(t not in defined or t == graph.input for t in graph.outputs):
        return f"graph outputs {graph.outputs} must be layer outputs"
    return None
