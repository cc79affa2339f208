"""Lowering: a calibrated QuantNet and its integer parameters -> the IntGraph (ir.py layouts).

Weights go from torch layouts to the IR's: conv [Cout][kh][kw][Cin], depthwise [C][kh][kw],
Linear columns permuted from torch's CHW flatten order to the HWC order the integer graph
holds. For a model with a decode_spec (the FCNN) the integer `decode` layer is appended
after the head, with uint8 sigmoid tables built from the head's int8 output scale.
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.ir import DTYPE_RANGE, IntGraph, Layer, TensorInfo
from d2d_deploy.quant.fakequant import QuantNet
from d2d_deploy.quant.int_params import LayerProof

DECODE_NAME = "decode"


def _hwc(shape_chw: tuple[int, int, int]) -> tuple[int, int, int]:
    c, h, w = shape_chw
    return (h, w, c)


def _ir_weight(op: str, w_q: np.ndarray, flat_from=None) -> np.ndarray:
    if op == "conv":
        return np.ascontiguousarray(w_q.transpose(0, 2, 3, 1)).astype(np.int8)
    if op == "dwconv":
        return np.ascontiguousarray(w_q[:, 0]).astype(np.int8)
    c, h, w = flat_from  # linear: column (c, y, x) of torch's flatten -> column (y, x, c)
    cout = w_q.shape[0]
    return np.ascontiguousarray(w_q.reshape(cout, c, h, w).transpose(0, 2, 3, 1).reshape(cout, -1)).astype(np.int8)


def sigmoid_lut(scale: float) -> np.ndarray:
    """uint8 [256]: round_half_up(255 * sigmoid(q * scale)) for q = -128..127 (index q + 128)."""
    q = np.arange(-128, 128, dtype=np.float64)
    return np.floor(255.0 / (1.0 + np.exp(-q * scale)) + 0.5).astype(np.uint8)


def to_intgraph(qnet: QuantNet, proofs: dict[str, LayerProof], meta: dict) -> IntGraph:
    tensors = {"input": TensorInfo("input", _hwc(qnet.tensor_shapes["input"]), "uint8", qnet.scales["input"])}
    layers: list[Layer] = []
    for q in qnet.qlayers:
        dtype = "uint8" if q.unsigned else "int8"
        if q.op == "maxpool":  # no requantization: same scale and dtype as the input
            dtype = tensors[q.inputs[0]].dtype
        tensors[q.output] = TensorInfo(q.output, _hwc(qnet.tensor_shapes[q.output]), dtype, qnet.scales[q.output])
        attrs = {k: tuple(int(v) for v in q.attrs[k]) for k in ("kernel", "stride", "pad") if k in q.attrs}
        if q.op == "avgpool" and q.attrs["kernel"] == tuple(qnet.tensor_shapes[q.inputs[0]][1:]):
            attrs["stride"] = (1, 1)  # global average pool: one window, stride irrelevant
        layer = Layer(q.name, q.op, list(q.inputs), q.output, attrs=attrs)
        lo, hi = DTYPE_RANGE[dtype]
        layer.out_lo, layer.out_hi = lo, hi
        proof = proofs.get(q.name)
        if proof is not None:
            layer.shift = int(proof.shift)
            layer.kappa = proof.kappa.astype(np.int32)
            layer.lambda_ = proof.lambda_.astype(np.int32)
            if proof.kappa2 is not None:
                layer.kappa2 = proof.kappa2.astype(np.int32)
            if proof.w_q is not None:
                layer.weight = _ir_weight(q.op, proof.w_q, q.attrs.get("flat_from"))
        layers.append(layer)
    outputs = list(dict.fromkeys(qnet.outputs))
    if qnet.decode is not None:
        head = qnet.outputs[0]
        lut = np.stack([sigmoid_lut(qnet.scales[head])] * 3)
        attrs = {"d_max_mm": int(round(float(qnet.decode["d_max"]) * 1000)), "cell_px": int(qnet.decode["cell_px"])}
        layers.append(Layer(DECODE_NAME, "decode", [head], DECODE_NAME, attrs=attrs, lut=lut))
        tensors[DECODE_NAME] = TensorInfo(DECODE_NAME, (4,), "int32", 1.0)
        outputs.append(DECODE_NAME)
    return IntGraph(qnet.graph_name, "input", outputs, tensors, layers, meta=meta)
