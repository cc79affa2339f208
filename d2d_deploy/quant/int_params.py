"""Integer parameters and the int32 overflow proof, per layer.

For each requantizing layer, the largest shift s (<= MAX_SHIFT) is chosen for which every
channel meets the int32 bound of d2d_deploy/proof.py (|kappa| * max|acc| + |lambda| < 2^31,
exactly in integers; the ONNX reader re-derives it on every model it reads), with kappa,
lambda from QLayer.int_params (the same code the fake-quant forward runs; the formula is
quant/requant.py's). The bound of the worst channel and its margin (log2(2^31 / bound) bits)
are recorded. If no shift fits, or a channel whose output can move by half an LSB gets kappa 0,
it is a QuantizationError naming the layer. So is a channel whose output can move by an LSB
and whose multiplier kappa / 2^shift is off by more than 2^-MIN_MULTIPLIER_BITS (the
precision gate).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from d2d_deploy.errors import QuantizationError
from d2d_deploy.proof import INT32_LIMIT, accumulator_bound, act_abs_max, max_abs_acc
from d2d_deploy.quant.fakequant import QLayer, QuantNet, weight_scale
from d2d_deploy.quant.requant import MAX_SHIFT

# Precision gate: every channel whose output can move by >= 1 LSB (|M| * max|acc| >= 1) must carry
# its multiplier M as kappa / 2^shift to within 2^-MIN_MULTIPLIER_BITS relative error (kappa >= 16).
MIN_MULTIPLIER_BITS = 5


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

    @property
    def kappas(self) -> np.ndarray:
        """The multipliers' integers, aligned with `multiplier` (add: kappa, kappa2)."""
        return self.kappa if self.kappa2 is None else np.concatenate([self.kappa, self.kappa2])

    @property
    def multiplier_rel_error(self) -> np.ndarray:
        """|kappa / 2^shift - M| / |M| per channel (add: per input); 0 where M = 0."""
        m = np.asarray(self.multiplier, np.float64)
        err = np.abs(self.kappas / 2.0**self.shift - m)
        return np.divide(err, np.abs(m), out=np.zeros_like(m), where=m != 0)

    @property
    def multiplier_matters(self) -> np.ndarray:
        """Channels (add: inputs) whose output can move by at least one LSB: |M| * max|acc| >= 1."""
        return np.abs(np.asarray(self.multiplier, np.float64)) * self.max_abs_acc >= 1

    @property
    def multiplier_bits(self) -> np.ndarray:
        """-log2 of the relative error per channel (inf when exact)."""
        with np.errstate(divide="ignore"):
            return -np.log2(self.multiplier_rel_error)


def _input_abs_max(qnet: QuantNet, name: str) -> int:
    return act_abs_max(qnet.unsigned[name])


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
    max_acc = max_abs_acc(q.op, in_max, len(kappa), p.get("w_q"), tuple(q.attrs.get("kernel", (1, 1))))
    if q.op == "add":
        return p, max_acc, accumulator_bound(kappa, max_acc[0], p["lambda_"], p["kappa2"], max_acc[1])
    return p, max_acc, accumulator_bound(kappa, max_acc, p["lambda_"])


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
    proof = LayerProof(shift, p["kappa"].astype(np.int64), p["kappa2"].astype(np.int64) if "kappa2" in p else None,
                       p["lambda_"].astype(np.int64), None if w_q is None else w_q.astype(np.int8),
                       max_acc, bound.astype(np.int64), mult)
    _check_precision(q.name, proof)
    return proof


def _check_precision(name: str, proof: LayerProof) -> None:
    """The precision gate (MIN_MULTIPLIER_BITS), on the channels whose output can move by an LSB."""
    bits = np.where(proof.multiplier_matters, proof.multiplier_bits, np.inf)
    c = int(np.argmin(bits))
    if bits[c] < MIN_MULTIPLIER_BITS:
        what = ("input 1" if c else "input 0") if proof.kappa2 is not None else f"channel {c}"
        raise QuantizationError(
            f"layer '{name}': {what}: multiplier {proof.multiplier[c]:.4g} is carried as kappa / 2^shift = "
            f"{int(proof.kappas[c])} / 2^{proof.shift} (relative error {100 * proof.multiplier_rel_error[c]:.1f} %, "
            f"{bits[c]:.1f} bits < the {MIN_MULTIPLIER_BITS} required): the layer's int32 bound limits its shift to "
            f"{proof.shift}; this channel's weight scale is far below the layer's largest")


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
