"""IntGraph -> integer ONNX (opset 17, IR version 8) that onnxruntime executes bit-exactly.

Encoding (see docs/DESIGN.md, "Integer ONNX encoding"): tensors are NCHW, activations
uint8/int8, every product and sum in int32 (ConvInteger) or int64 (Mul/Add).
  conv/dwconv/avgpool: ConvInteger (avgpool: all-ones depthwise weight) -> requant
  linear:  ConvInteger whose kernel is the whole input -> requant (out [1, C, 1, 1]); not
           MatMulInteger: onnxruntime 1.30-1.32's uint8 x int8 MatMulInteger saturates pair
           sums to int16 on AVX2 CPUs without VNNI, so it is not exact on every machine
  maxpool: MaxPool on uint8/int8
  add:     Cast int64 x2 -> Mul kappa, Mul kappa2 -> Add -> Add lambda -> floor shift/clip/cast
  decode:  Cast int64 -> Add 128 -> Gather the int64 LUTs -> ReduceSum -> integer Div -> int32 [1, 4]
  requant: Cast int64 -> Mul kappa -> Add lambda -> [Sub Mod(t, 2^s)] -> Div 2^s -> Clip -> Cast
Integer Div truncates toward zero; that equals the floor when t >= 0 or when the result is
clamped at a lower bound >= 0 anyway, so the Mod correction is emitted only for lo < 0.
No float op, no BitShift (unsigned only), no QLinear*/QDQ (float rounding). The non-array
part of the IntGraph travels as JSON in metadata_props (metadata.py); the arrays are the
initializers (params.py). Node names are "<layer>/<step>"; each layer's result tensor
carries the IntGraph tensor name.
"""
from __future__ import annotations

import json

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from d2d_deploy import __version__
from d2d_deploy.atomic import write_bytes_atomic
from d2d_deploy.ir import IntGraph, Layer
from d2d_deploy.onnx_io.metadata import GRAPH_KEY, VERSION_KEY, graph_to_json, to_jsonable
from d2d_deploy.onnx_io.initializers import LUT_NAMES, parameter_tensors
from d2d_deploy.onnx_io.validate import graph_problem

OPSET = 17
IR_VERSION = 8
ONNX_DTYPE = {"uint8": TensorProto.UINT8, "int8": TensorProto.INT8, "int32": TensorProto.INT32}
INTEGER_OPS = frozenset({
    "ConvInteger", "MaxPool", "Cast", "Mul", "Add", "Sub", "Mod", "Div", "Clip",
    "Equal", "Where", "Reshape", "Gather", "ReduceSum", "Concat",
})
DECODE_OUTPUTS = ("u_q8", "v_q8", "d_mm", "led_u8")


def onnx_shape(shape: tuple[int, ...]) -> list[int]:
    """IR tensor shape -> ONNX shape: (H, W, C) -> [1, C, H, W]; decode (4,) -> [1, 4]."""
    if len(shape) == 3:
        h, w, c = shape
        return [1, c, h, w]
    return [1, *shape]


def value_info(graph: IntGraph, name: str) -> onnx.ValueInfoProto:
    info = graph.tensor(name)
    return helper.make_tensor_value_info(name, ONNX_DTYPE[info.dtype], onnx_shape(info.shape))


class _Emitter:
    """Collects nodes and initializers of one graph, in order."""

    def __init__(self):
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []

    def const(self, name: str, array) -> str:
        self.initializers.append(numpy_helper.from_array(np.asarray(array), name))
        return name

    def node(self, op: str, inputs: list[str], output: str, name: str, doc: str = "", **attrs) -> str:
        self.nodes.append(helper.make_node(op, inputs, [output], name=name, doc_string=doc, **attrs))
        return output


def _int64(value) -> np.ndarray:
    return np.array(value, dtype=np.int64)


def _requant(e: _Emitter, layer: Layer, acc: str, out: str, out_dtype: str) -> str:
    """acc (int32) -> clamp(floor((kappa * acc + lambda) / 2^shift), lo, hi) as out_dtype."""
    p = layer.name
    acc64 = e.node("Cast", [acc], f"{p}/acc_int64", f"{p}/acc_to_int64", to=TensorProto.INT64)
    scaled = e.node("Mul", [acc64, f"{p}/kappa"], f"{p}/scaled", f"{p}/requant_mul")
    biased = e.node("Add", [scaled, f"{p}/lambda"], f"{p}/biased", f"{p}/requant_add")
    return _floor_shift_clip_cast(e, layer, biased, out, out_dtype)


def _floor_shift_clip_cast(e: _Emitter, layer: Layer, t: str, out: str, out_dtype: str) -> str:
    p = layer.name
    divisor = e.const(f"{p}/shift_divisor", _int64(1 << layer.shift))
    if layer.out_lo < 0:  # make t a multiple of 2^s first, so truncating Div == floor
        remainder = e.node("Mod", [t, divisor], f"{p}/remainder", f"{p}/floor_mod", fmod=0)
        t = e.node("Sub", [t, remainder], f"{p}/floored", f"{p}/floor_sub")
    shifted = e.node("Div", [t, divisor], f"{p}/shifted", f"{p}/requant_div")
    lo, hi = e.const(f"{p}/clip_lo", _int64(layer.out_lo)), e.const(f"{p}/clip_hi", _int64(layer.out_hi))
    clipped = e.node("Clip", [shifted, lo, hi], f"{p}/clipped", f"{p}/clip")
    return e.node("Cast", [clipped], out, f"{p}/cast_out", to=ONNX_DTYPE[out_dtype])


def _window_attrs(layer: Layer) -> dict:
    return {"kernel_shape": list(layer.kernel), "strides": list(layer.stride), "pads": list(layer.pad)}


def _layer_doc(layer: Layer) -> str:
    geometry = f" kernel {layer.kernel} stride {layer.stride} pad {layer.pad}" if "kernel" in layer.attrs else ""
    if layer.op in ("conv", "dwconv", "linear", "avgpool"):
        return f"{layer.op}{geometry}: y = clamp((kappa*acc + lambda) >> {layer.shift}, {layer.out_lo}, {layer.out_hi})"
    if layer.op == "add":
        return f"add: y = clamp((kappa*x0 + kappa2*x1 + lambda) >> {layer.shift}, {layer.out_lo}, {layer.out_hi})"
    if layer.op == "maxpool":
        return f"maxpool{geometry}"
    return f"decode: {', '.join(DECODE_OUTPUTS)} (int32), d_max_mm {layer.attrs['d_max_mm']}, cell_px {layer.attrs['cell_px']}"


def _encode_conv_like(e: _Emitter, graph: IntGraph, layer: Layer) -> None:
    p, x = layer.name, layer.inputs[0]
    channels = graph.in_shape(layer)[2]
    if layer.op == "avgpool":  # window sum = depthwise conv with ones; the requant divides
        weight = e.const(f"{p}/window_ones", np.ones((channels, 1, *layer.kernel), np.int8))
    else:
        weight = f"{p}/weight"
    group = 1 if layer.op == "conv" else channels
    acc = e.node("ConvInteger", [x, weight], f"{p}/acc", f"{p}/ConvInteger", doc=_layer_doc(layer),
                 group=group, dilations=[1, 1], **_window_attrs(layer))
    _requant(e, layer, acc, layer.output, graph.tensor(layer.output).dtype)


def _encode_linear(e: _Emitter, graph: IntGraph, layer: Layer) -> None:
    p, x = layer.name, layer.inputs[0]
    h, w, _ = graph.in_shape(layer)
    acc = e.node("ConvInteger", [x, f"{p}/weight"], f"{p}/acc", f"{p}/ConvInteger", doc=_layer_doc(layer),
                 group=1, dilations=[1, 1], kernel_shape=[h, w], strides=[1, 1], pads=[0, 0, 0, 0])
    _requant(e, layer, acc, layer.output, graph.tensor(layer.output).dtype)


def _encode_add(e: _Emitter, graph: IntGraph, layer: Layer) -> None:
    p = layer.name
    x0 = e.node("Cast", [layer.inputs[0]], f"{p}/x0_int64", f"{p}/x0_to_int64", doc=_layer_doc(layer), to=TensorProto.INT64)
    x1 = e.node("Cast", [layer.inputs[1]], f"{p}/x1_int64", f"{p}/x1_to_int64", to=TensorProto.INT64)
    a = e.node("Mul", [x0, f"{p}/kappa"], f"{p}/x0_scaled", f"{p}/mul_kappa")
    b = e.node("Mul", [x1, f"{p}/kappa2"], f"{p}/x1_scaled", f"{p}/mul_kappa2")
    s = e.node("Add", [a, b], f"{p}/sum", f"{p}/add_inputs")
    t = e.node("Add", [s, f"{p}/lambda"], f"{p}/biased", f"{p}/add_lambda")
    _floor_shift_clip_cast(e, layer, t, layer.output, graph.tensor(layer.output).dtype)


def _encode_decode(e: _Emitter, graph: IntGraph, layer: Layer) -> None:
    """The ir.py decode formulas; every division has positive operands, so Div is the floor.

    S == 0 (every P is 0) switches P to 1 in every cell (Where), so the divisor is >= 1.
    """
    p = layer.name
    h, w, _ = graph.in_shape(layer)
    cell = int(layer.attrs["cell_px"])
    x = e.node("Cast", [layer.inputs[0]], f"{p}/maps_int64", f"{p}/to_int64", doc=_layer_doc(layer), to=TensorProto.INT64)
    index = e.node("Add", [x, e.const(f"{p}/lut_offset", _int64(128))], f"{p}/lut_index", f"{p}/add_128")
    maps = []
    for k, (table, short) in enumerate(zip(LUT_NAMES, ("P", "D", "L"))):
        channel = e.node("Gather", [index, e.const(f"{p}/channel_{k}", _int64(k))], f"{p}/{short}_index", f"{p}/{short}_select", axis=1)
        maps.append(e.node("Gather", [f"{p}/{table}", channel], f"{p}/{short}", f"{p}/{short}_lut", axis=0))  # [1, H, W]
    pos, depth, led = maps
    axes = e.const(f"{p}/sum_axes", _int64([1, 2]))

    def total(value: str, label: str) -> str:
        return e.node("ReduceSum", [value, axes], f"{p}/sum_{label}", f"{p}/sum_{label}", keepdims=0)

    empty = e.node("Equal", [total(pos, "P"), e.const(f"{p}/zero", _int64([0]))], f"{p}/P_is_empty", f"{p}/P_is_empty")
    pos = e.node("Where", [empty, e.const(f"{p}/one", _int64([1])), pos], f"{p}/P_or_uniform", f"{p}/P_or_uniform")
    s_safe = total(pos, "P_used")
    # cell centres in half pixels, 2 * (cell * k + (cell - 1) / 2); * 128 makes pixels * 256
    col = e.const(f"{p}/col_coord", (2 * cell * np.arange(w, dtype=np.int64) + cell - 1).reshape(1, 1, w))
    row = e.const(f"{p}/row_coord", (2 * cell * np.arange(h, dtype=np.int64) + cell - 1).reshape(1, h, 1))
    q8 = e.const(f"{p}/q8_scale", _int64([128]))
    results = []
    for label, coord in (("u", col), ("v", row)):
        weighted = total(e.node("Mul", [pos, coord], f"{p}/P_times_{label}", f"{p}/P_times_{label}"), f"P_{label}")
        numerator = e.node("Mul", [weighted, q8], f"{p}/{label}_numerator", f"{p}/{label}_times_128")
        results.append(e.node("Div", [numerator, s_safe], f"{p}/{label}_q8", f"{p}/{label}_div"))
    pd = total(e.node("Mul", [pos, depth], f"{p}/P_times_D", f"{p}/P_times_D"), "PD")
    d_num = e.node("Mul", [pd, e.const(f"{p}/d_max_mm", _int64([int(layer.attrs["d_max_mm"])]))], f"{p}/d_numerator", f"{p}/d_times_dmax")
    d_den = e.node("Mul", [s_safe, e.const(f"{p}/lut_full_scale", _int64([255]))], f"{p}/d_denominator", f"{p}/d_times_255")
    results.append(e.node("Div", [d_num, d_den], f"{p}/d_mm", f"{p}/d_div"))
    pl = total(e.node("Mul", [pos, led], f"{p}/P_times_L", f"{p}/P_times_L"), "PL")
    results.append(e.node("Div", [pl, s_safe], f"{p}/led_u8", f"{p}/led_div"))
    joined = e.node("Concat", results, f"{p}/uvdl", f"{p}/concat", axis=0)
    shaped = e.node("Reshape", [joined, e.const(f"{p}/out_shape", _int64([1, 4]))], f"{p}/uvdl_1x4", f"{p}/to_1x4")
    lo, hi = e.const(f"{p}/int32_lo", _int64(-(2**31))), e.const(f"{p}/int32_hi", _int64(2**31 - 1))
    clipped = e.node("Clip", [shaped, lo, hi], f"{p}/clipped", f"{p}/clip")
    e.node("Cast", [clipped], layer.output, f"{p}/cast_out", to=TensorProto.INT32)


ENCODERS = {"conv": _encode_conv_like, "dwconv": _encode_conv_like, "avgpool": _encode_conv_like,
            "linear": _encode_linear, "add": _encode_add, "decode": _encode_decode}


def _encode_layer(e: _Emitter, graph: IntGraph, layer: Layer) -> None:
    for name, array in parameter_tensors(layer, graph.in_shape(layer)).items():
        e.const(name, array)
    if layer.op == "maxpool":
        e.node("MaxPool", [layer.inputs[0]], layer.output, f"{layer.name}/MaxPool", doc=_layer_doc(layer), **_window_attrs(layer))
    else:
        ENCODERS[layer.op](e, graph, layer)


def model_props(graph: IntGraph) -> dict[str, str]:
    """metadata_props: the IntGraph JSON, the tool version, input scale and output decoding."""
    image = graph.tensor(graph.input)
    decode_inputs = {layer.inputs[0] for layer in graph.layers if layer.op == "decode"}
    rule = graph.meta.get("decode", {}).get("how_to_decode")  # quant/int_decode.HEAD_DECODE_RULE
    outputs = {}
    for name in graph.outputs:
        info = graph.tensor(name)
        producer = next(l for l in graph.layers if l.output == name)
        entry = {"dtype": info.dtype, "shape_hwc": list(info.shape), "scale": float(info.scale)}
        if producer.op == "decode":
            entry.update(fields=list(DECODE_OUTPUTS), units=["pixels * 256", "pixels * 256", "millimetres", "probability * 255"],
                         d_max_mm=int(producer.attrs["d_max_mm"]), cell_px=int(producer.attrs["cell_px"]))
        if rule is not None and (producer.op == "decode" or name in decode_inputs):
            entry["how_to_decode"] = rule
        outputs[name] = entry
    return {
        VERSION_KEY: __version__,
        GRAPH_KEY: graph_to_json(graph),
        "input_scale": repr(float(graph.meta.get("input_scale", image.scale))),
        "input_layout": f"uint8 [1, {image.shape[2]}, {image.shape[0]}, {image.shape[1]}] (NCHW; the IR and C use HWC)",
        "output_decoding": json.dumps(to_jsonable(outputs)),
    }


def build_model(graph: IntGraph) -> onnx.ModelProto:
    """The ONNX model of a valid IntGraph (raises ValueError naming the first inconsistency)."""
    if problem := graph_problem(graph):
        raise ValueError(f"graph '{graph.name}': {problem}")
    e = _Emitter()
    for layer in graph.layers:
        _encode_layer(e, graph, layer)
    others = [t for t in graph.tensors if t != graph.input and t not in graph.outputs]
    onnx_graph = helper.make_graph(
        e.nodes, graph.name, [value_info(graph, graph.input)], [value_info(graph, t) for t in graph.outputs],
        initializer=e.initializers, value_info=[value_info(graph, t) for t in others],
        doc_string=f"d2d_deploy integer graph '{graph.name}': {len(graph.layers)} layers, NCHW uint8/int8 activations",
    )
    model = helper.make_model(onnx_graph, opset_imports=[helper.make_opsetid("", OPSET)], ir_version=IR_VERSION,
                              producer_name="d2d_deploy", producer_version=__version__,
                              doc_string="Integer network written by d2d-deploy; exact in onnxruntime (int32/int64 ops only).")
    helper.set_model_props(model, model_props(graph))
    return model


def write_onnx(graph: IntGraph, path) -> None:
    """Encode, check (onnx.checker, full) and write atomically (temp file + rename)."""
    model = build_model(graph)
    onnx.checker.check_model(model, full_check=True)
    write_bytes_atomic(path, model.SerializeToString())
