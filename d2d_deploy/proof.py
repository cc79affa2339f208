"""The int32 bound of the integer contract, derived once (torch-free).

Requantization (d2d_deploy/ir.py) computes t = kappa[c] * acc + lambda_[c] in int32. It cannot
overflow if, per output channel c,
    |kappa[c]| * max|acc[c]| + |lambda[c]| < 2^31,
    max|acc[c]| = A * sum|w_q[c]|   (conv, dwconv, linear; A = 255 for uint8 inputs, 128 for int8)
                = A * kh * kw       (avgpool)
    and for add: |kappa| * A0 + |kappa2| * A1 + |lambda| < 2^31.
The quantizer (quant/int_params.py) chooses each layer's shift with these functions (kappa and
lambda themselves come from quant/requant.py, which re-exports `accumulator_bound`); the ONNX
reader calls `proof_problem` on every model it reads, so report, codegen and verify refuse a
model (edited, or written elsewhere) whose C could overflow on inputs nobody tried.
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.ir import DTYPE_RANGE, IntGraph
from d2d_deploy.sim import INT32_LIMIT

__all__ = ["INT32_LIMIT", "accumulator_bound", "act_abs_max", "max_abs_acc", "proof_problem"]
REQUANT_OPS = ("conv", "dwconv", "linear", "avgpool", "add")


def act_abs_max(unsigned: bool) -> int:
    """Largest |x| of an activation: uint8 255, int8 128."""
    return max(abs(v) for v in DTYPE_RANGE["uint8" if unsigned else "int8"])


def max_abs_acc(op: str, in_max: list[int], n_channels: int, w_q: np.ndarray | None = None,
                kernel: tuple[int, int] = (1, 1)) -> np.ndarray:
    """max|acc| per output channel (int64): A * sum|w_q[c]| (any weight layout, channels first),
    A * kh * kw (avgpool), or the two input bounds (add); A = in_max[0]."""
    if op == "add":
        return np.array(in_max, dtype=np.int64)
    if op == "avgpool":
        return np.full(n_channels, in_max[0] * kernel[0] * kernel[1], dtype=np.int64)
    return in_max[0] * np.abs(w_q.astype(np.int64)).reshape(n_channels, -1).sum(axis=1)


def _exact(x) -> np.ndarray:
    """Integers (int arrays, or float arrays holding integers) as Python ints: products cannot wrap."""
    return np.asarray(x).astype(np.int64).astype(object)


def accumulator_bound(kappa, max_abs_acc, lambda_, kappa2=None, max_abs_acc2=None) -> np.ndarray:
    """|kappa| * max|acc| + |lambda| (+ |kappa2| * max|acc2| for add) per channel, exactly (an
    object array of Python ints, so a crafted model's products cannot wrap around int64)."""
    bound = np.abs(_exact(kappa)) * _exact(max_abs_acc) + np.abs(_exact(lambda_))
    if kappa2 is not None:
        bound = bound + np.abs(_exact(kappa2)) * _exact(max_abs_acc2)
    return bound


def proof_problem(graph: IntGraph) -> str | None:
    """The worst channel of the first layer whose int32 bound fails, as one line, or None."""
    for layer in graph.layers:
        if layer.op not in REQUANT_OPS:
            continue
        in_max = [act_abs_max(graph.tensor(name).dtype == "uint8") for name in layer.inputs]
        acc = max_abs_acc(layer.op, in_max, len(layer.kappa), layer.weight, layer.kernel)
        if layer.op == "add":
            bound = accumulator_bound(layer.kappa, acc[0], layer.lambda_, layer.kappa2, acc[1])
        else:
            bound = accumulator_bound(layer.kappa, acc, layer.lambda_)
        c = max(range(len(bound)), key=lambda i: bound[i])
        if bound[c] >= INT32_LIMIT:
            where = "" if layer.op == "add" else f" channel {c}:"
            return (f"layer '{layer.name}':{where} |kappa| * max|acc| + |lambda| = {int(bound[c]):,} >= 2^31 = "
                    f"{INT32_LIMIT:,}: the int32 requantization can overflow (the model breaks its int32 proof)")
    return None
