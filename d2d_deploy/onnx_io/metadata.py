"""The non-array part of an IntGraph as JSON (stored in the ONNX model's metadata_props).

`graph_to_json(graph)` / `graph_from_json(text, arrays)` carry everything the integer
arrays do not: names, tensor shapes/dtypes/scales, each layer's op, inputs, output, attrs,
shift and clamp, and graph.meta. JSON has no tuples and no numpy types, so values are
tagged where needed to come back identical: a tuple is {"__tuple__": [...]}, an ndarray
{"__ndarray__": [...], "dtype": "..."}; numpy scalars become Python numbers; floats are
written with repr precision (exact round trip).
"""
from __future__ import annotations

import json
from typing import Any

import numpy as np

from d2d_deploy.ir import IntGraph, Layer, TensorInfo

FORMAT_VERSION = 2  # 2: linear layers are a whole-input ConvInteger (writer.py), not MatMulInteger
GRAPH_KEY = "d2d_deploy.graph"
VERSION_KEY = "d2d_deploy.version"


def to_jsonable(value: Any) -> Any:
    """Tag tuples/ndarrays and unwrap numpy scalars so json.dumps round-trips them exactly."""
    if isinstance(value, tuple):
        return {"__tuple__": [to_jsonable(v) for v in value]}
    if isinstance(value, list):
        return [to_jsonable(v) for v in value]
    if isinstance(value, dict):
        for key in value:
            if not isinstance(key, str):
                raise ValueError(f"metadata key {key!r} is not a string (JSON objects have string keys)")
        return {k: to_jsonable(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return {"__ndarray__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"metadata value {value!r} of type {type(value).__name__} cannot be stored as JSON")


def from_jsonable(value: Any) -> Any:
    if isinstance(value, list):
        return [from_jsonable(v) for v in value]
    if isinstance(value, dict):
        if set(value) == {"__tuple__"}:
            return tuple(from_jsonable(v) for v in value["__tuple__"])
        if set(value) == {"__ndarray__", "dtype"}:
            return np.array(value["__ndarray__"], dtype=value["dtype"])
        return {k: from_jsonable(v) for k, v in value.items()}
    return value


def graph_to_json(graph: IntGraph) -> str:
    doc = {
        "format": FORMAT_VERSION,
        "name": graph.name,
        "input": graph.input,
        "outputs": list(graph.outputs),
        "tensors": [{"name": t.name, "shape": [int(s) for s in t.shape], "dtype": t.dtype, "scale": float(t.scale)}
                    for t in graph.tensors.values()],
        "layers": [{"name": l.name, "op": l.op, "inputs": list(l.inputs), "output": l.output,
                    "attrs": to_jsonable(l.attrs), "shift": int(l.shift), "out_lo": int(l.out_lo), "out_hi": int(l.out_hi)}
                   for l in graph.layers],
        "meta": to_jsonable(graph.meta),
    }
    return json.dumps(doc, sort_keys=False)


class MetadataError(ValueError):
    """The metadata JSON lacks a field or has one of the wrong type (message: the field)."""


def _get(doc: dict, key: str, kind, where: str):
    if not isinstance(doc, dict) or key not in doc:
        raise MetadataError(f"{where} lacks '{key}'")
    value = doc[key]
    if (kind is int and isinstance(value, bool)) or not isinstance(value, kind):
        raise MetadataError(f"{where}.{key} has type {type(value).__name__}")
    return value


def graph_from_json(text: str, arrays_of) -> IntGraph:
    """Rebuild the IntGraph; `arrays_of(layer_name, op)` returns that layer's array fields as a dict."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MetadataError(f"'{GRAPH_KEY}' is not valid JSON ({exc.msg} at char {exc.pos})") from None
    if _get(doc, "format", int, GRAPH_KEY) != FORMAT_VERSION:
        raise MetadataError(f"{GRAPH_KEY}.format is {doc['format']}, this reader knows {FORMAT_VERSION}"
                            " (re-run d2d-deploy quantize to rewrite the model)")
    tensors = {}
    for i, t in enumerate(_get(doc, "tensors", list, GRAPH_KEY)):
        where = f"{GRAPH_KEY}.tensors[{i}]"
        shape = _get(t, "shape", list, where)
        if not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape):
            raise MetadataError(f"{where}.shape {shape} is not a list of positive integers")
        name = _get(t, "name", str, where)
        if name in tensors:
            raise MetadataError(f"{where}: tensor name '{name}' appears twice")
        scale = _get(t, "scale", (int, float), where)
        tensors[name] = TensorInfo(name, tuple(shape), _get(t, "dtype", str, where), float(scale))
    layers = []
    for i, l in enumerate(_get(doc, "layers", list, GRAPH_KEY)):
        where = f"{GRAPH_KEY}.layers[{i}]"
        name, op = _get(l, "name", str, where), _get(l, "op", str, where)
        inputs = _get(l, "inputs", list, where)
        if not all(isinstance(t, str) for t in inputs):
            raise MetadataError(f"{where}.inputs must be tensor names")
        layer = Layer(name, op, list(inputs), _get(l, "output", str, where), attrs=from_jsonable(_get(l, "attrs", dict, where)),
                      shift=_get(l, "shift", int, where), out_lo=_get(l, "out_lo", int, where), out_hi=_get(l, "out_hi", int, where))
        for field, array in arrays_of(name, op).items():
            setattr(layer, field, array)
        layers.append(layer)
    outputs = _get(doc, "outputs", list, GRAPH_KEY)
    return IntGraph(_get(doc, "name", str, GRAPH_KEY), _get(doc, "input", str, GRAPH_KEY), list(outputs), tensors, layers,
                    meta=from_jsonable(_get(doc, "meta", dict, GRAPH_KEY)))
