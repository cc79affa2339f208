"""Integer parameters and the int32 overflow proof, per layer.

For each requantizing layer, the largest shift s (<= MAX_SHIFT) is chosen for which every
channel c satisfies, exactly in integers,
    |kappa[c]| * max|acc[c]| + |lambda[c]| < 2^31,
    max|acc[c]| = A * sum|w_q[c]|   (conv, dwconv, linear; A = 255 for uint8 inputs, 128 for int8)
                = A * kh * kw       (avgpool)
    and for add: |kappa| * A0 + |kappa2| * A1 + |lambda| < 2^31,
with kappa, lambda from QLayer.int_params (the same code the fake-quant forward runs; the
formula and the bound are quant/requant.py's). The
bound of the worst channel and its margin (log2(2^31 / bound) bits) are recorded. If no shift
fits, or a channel whose output can move by half an LSB gets kappa 0, it is a
QuantizationError naming the layer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from d2d_deploy.errors import QuantizationError
from d2d_deploy.ir import DTYPE_RANGE
from d2d_deploy.quant.fakequant import QLayer, QuantNet, weight_scale
from d2d_deploy.quant.requant import INT32_LIMIT, MAX_SHIFT, accumulator_bound


@dataclass
class LayerProof:
    shift: int
    kappa: np.ndarray  # int64 per channel ([1] for add)
    kappa2: np.ndarray | None
    lambda_: np.ndarray
    w_q: np.ndarray | None  # int8 in the torch layout
    max_abs_acc: np.ndarray  # int64 per channel (add: the two input bounds)
    bound: np.ndarray  # int64 per channel: |kappa| * max|acc| + |lambda|
    multiplier: np.ndarray  # the real multiplier M per channel (add: both)

    @property
    def worst_bound(self) -> int:
        return int(self.bound.max())

    @property
    def margin_bits(self) -> float:
        return math.log2(INT32_LIMIT / max(self.worst_bound, 1))


def _input_abs_max(qnet: QuantNet, name: str) -> int:
    return max(abs(v) for v in DTYPE_RANGE["uint8" if qnet.unsigned[name] else "int8"])


def _multiplier(q: QLayer) -> np.ndarray:
    if q.op in ("conv", "dwconv", "linear"):
        return (q.s_in[0] * weight_scale(q.weight.double()) / q.s_out).numpy()
    if q.op == "avgpool":
        kh, kw = q.attrs["kernel"]
        return np.full(q.out_channels, q.s_in[0] / (kh * kw * q.s_out))
    return np.array([q.s_in[0] / q.s_out, q.s_in[1] / q.s_out])


def _candidate(q: QLayer, shift: int, in_max: list[int]):
    """Integer parameters at `shift` and their per-channel bound (exact int64), or None if too big."""
    with torch.no_grad():
        p = {k: v.numpy() for k, v in q.int_params(shift).items()}
    if any(np.abs(v).max() >= INT32_LIMIT for v in p.values()):
        return None
    kappa = p["kappa"].astype(np.int64)
    lam = p["lambda_"].astype(np.int64)
    w_q = p.get("w_q")
    if q.op == "add":
        kappa2 = p["kappa2"].astype(np.int64)
        max_acc = np.array(in_max, dtype=np.int64)
        return p, max_acc, accumulator_bound(kappa, max_acc[0], lam, kappa2, max_acc[1])
    if q.op == "avgpool":
        kh, kw = q.attrs["kernel"]
        max_acc = np.full(q.out_channels, in_max[0] * kh * kw, dtype=np.int64)
    else:
        max_acc = in_max[0] * np.abs(w_q.astype(np.int64)).reshape(len(kappa), -1).sum(axis=1)
    # float pre-check: products far beyond 2^31 could overflow int64 on the exact path
    if float((np.abs(kappa).astype(np.float64) * max_acc).max()) >= 2.0 * INT32_LIMIT:
        return None
    return p, max_acc, accumulator_bound(kappa, max_acc, lam)


def derive_layer(qnet: QuantNet, q: QLayer) -> LayerProof:
    in_max = [_input_abs_max(qnet, name) for name in q.inputs]
    for shift in range(MAX_SHIFT, -1, -1):
        found = _candidate(q, shift, in_max)
        if found is not None and int(found[2].max()) < INT32_LIMIT:
            break
    else:
        raise QuantizationError(
            f"layer '{q.name}': no shift meets the int32 bound |kappa|*max|acc| + |lambda| < 2^31, not even 0 "
            f"(output scale {q.s_out:.3g} is too fine for its inputs)")
    p, max_acc, bound = found
    mult = _multiplier(q)
    if q.op != "add":
        kappa = p["kappa"]
        alive = (max_acc > 0) if q.op != "avgpool" else np.ones(len(kappa), bool)
        lost = np.flatnonzero((kappa == 0) & alive & (np.abs(mult) * max_acc >= 0.5))
        if lost.size:
            c = int(lost[0])
            raise QuantizationError(
                f"layer '{q.name}': channel {c}: kappa rounds to 0 at the largest shift that fits ({shift}); "
                f"its multiplier {mult[c]:.3g} is below the int32 precision of this layer")
    elif (p["kappa"] == 0).any() or (p["kappa2"] == 0).any():
        raise QuantizationError(f"layer '{q.name}': an input's multiplier rounds to 0 at shift {shift}")
    w_q = p.get("w_q")
    return LayerProof(shift, p["kappa"].astype(np.int64), p["kappa2"].astype(np.int64) if "kappa2" in p else None,
                      p["lambda_"].astype(np.int64), None if w_q is None else w_q.astype(np.int8),
                      max_acc, bound.astype(np.int64), mult)


def derive_params(qnet: QuantNet) -> dict[str, LayerProof]:
    """Choose every layer's shift (stored in the QLayer) and return the proofs by layer name."""
    proofs: dict[str, LayerProof] = {}
    for q in qnet.qlayers:
        if q.op == "maxpool":
            continue
        proof = derive_layer(qnet, q)
        q.shift = proof.shift
        proofs[q.name] = proof
    return proofs
