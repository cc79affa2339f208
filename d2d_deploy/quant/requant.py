"""The contract's requantization parameters, stated once: kappa and lambda from real numbers, the int32 bound.

A requantizing layer computes y = clamp(floor((kappa * acc + lambda) / 2^shift), lo, hi)
(d2d_deploy/ir.py). For the real map y = M * acc + offset, at a shift s:
    kappa  = round_half_up(M * 2^s)
    lambda = round_half_up(offset * 2^s) + 2^(s-1)   (the rounding term; 0 at s = 0)
with round_half_up(x) = floor(x + 0.5) (`fixed_point`). The int32 proof needs, per channel,
    |kappa| * max|acc| + |lambda| < 2^31           (`accumulator_bound`, d2d_deploy/proof.py; add: one term per input)
and the quantizer takes the largest s <= MAX_SHIFT for which it holds (quant/int_params.py).
fakequant.QLayer.int_params applies `fixed_point` to torch tensors (straight-through floors
for QAT); the test graph builders (tests/random_graphs.py) apply it to numpy arrays.
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.proof import INT32_LIMIT, accumulator_bound

__all__ = ["INT32_LIMIT", "MAX_SHIFT", "accumulator_bound", "fixed_point", "requant_params", "rounding_term"]
MAX_SHIFT = 30


def rounding_term(shift: int) -> int:
    """2^(shift-1), the half LSB added to lambda so that floor division rounds half up; 0 at shift 0."""
    return (1 << (shift - 1)) if shift > 0 else 0


def fixed_point(x, shift: int, floor=np.floor):
    """round_half_up(x * 2^shift) as floor(x * 2^shift + 0.5); `floor` fits x's type (numpy, torch, STE)."""
    return floor(x * float(2**shift) + 0.5)


def requant_params(mult: np.ndarray, offset: np.ndarray, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """(kappa, lambda) as int64 arrays for the real map mult * acc + offset at `shift`."""
    kappa = fixed_point(np.asarray(mult, np.float64), shift).astype(np.int64)
    lambda_ = fixed_point(np.asarray(offset, np.float64), shift).astype(np.int64) + rounding_term(shift)
    return kappa, lambda_
