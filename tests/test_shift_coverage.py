"""Requantization shifts at the edges of 0..31 through every rung: the simulator, onnxruntime,
the host C (gcc ASan+UBSan) and the RV32 C under QEMU, every layer bit-exact.

The quantizer picks shifts near the int32 bound (mostly 16..22), so shift 0 (no rounding term)
and shifts 24..31 (t >> 31 of an int32) never occur in its graphs. Here two graphs force them,
one shift per layer and every requantizing op (conv 3x3/5x5/1x1, dwconv, avgpool, add,
linear): "high" runs shifts 24..31 in turn, "zero" shift 0 on every op. At shift 0 each
layer's kappa/lambda are the builder's calibrated map rescaled; at the high shifts kappa is the
largest the int32 bound allows (d2d_deploy/proof.py checks it). Each layer's output takes more
than one value on the test frames (a rung that got a shift wrong would differ).
"""
from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from d2d_deploy import sim
from d2d_deploy.codegen import build as cbuild
from d2d_deploy.proof import INT32_LIMIT, accumulator_bound, act_abs_max, max_abs_acc, proof_problem
from d2d_deploy.verify import get_backend, run_verification
from random_graphs import GraphBuilder
from test_codegen_support import build_shared, frames, make_project, run_and_compare


def _force_shift(graph, layer, shift: int) -> None:
    """Shift 0: the layer's calibrated map rescaled (kappa at least +-1). Shifts > 0: the largest
    kappa the int32 bound allows, so that t >> shift still spreads the outputs; lambda is the
    rounding term on even channels, 0 on odd ones (t < 0 then gives -1)."""
    kappas = [layer.kappa] + ([layer.kappa2] if layer.kappa2 is not None else [])
    in_max = [act_abs_max(graph.tensor(t).dtype == "uint8") for t in layer.inputs]
    acc = max_abs_acc(layer.op, in_max, len(layer.kappa), layer.weight, layer.kernel)
    rounding = (1 << (shift - 1)) if shift > 0 else 0
    if shift == 0:
        old_rounding = (1 << (layer.shift - 1)) if layer.shift > 0 else 0
        scale = 2.0 ** -layer.shift
        new = [np.round(k * scale).astype(np.int64) for k in kappas]
        new = [np.where(n == 0, np.where(k < 0, -1, 1), n) for n, k in zip(new, kappas)]
        lam = np.round((layer.lambda_.astype(np.int64) - old_rounding) * scale).astype(np.int64)
    else:
        lam = np.where(np.arange(len(layer.lambda_)) % 2 == 0, rounding, 0).astype(np.int64)  # with and without it
        room = INT32_LIMIT - 1 - rounding
        if layer.op == "add":  # split the room between the two inputs
            new = [np.sign(k).astype(np.int64) * (room // 2 // a) for k, a in zip(kappas, acc)]
        else:
            new = [np.where(kappas[0] < 0, -1, 1) * (room // acc)]
    bound = accumulator_bound(new[0], acc[0], lam, new[1], acc[1]) if len(new) > 1 else accumulator_bound(new[0], acc, lam)
    assert max(bound) < INT32_LIMIT
    layer.kappa = new[0].astype(np.int32)
    if len(new) > 1:
        layer.kappa2 = new[1].astype(np.int32)
    layer.lambda_ = lam.astype(np.int32)
    layer.shift = shift


FORCED = ("conv3", "dw", "pw", "avg", "add", "conv5", "conv3b", "fc")  # get shifts 24..31 in "high"


def shift_graph(kind: str, seed: int = 3):
    """Two full-range int8 tensors x, y (builder shifts), then one branch per op reading them,
    so that every forced layer sees wide inputs."""
    b = GraphBuilder(f"shifts_{kind}", (13, 17, 3), seed)
    x = b.conv("x", "input", 8, dtype="int8", relu=False)
    y = b.conv("y", "input", 8, kernel=(1, 1), dtype="int8", relu=False)
    outs = [b.conv("conv3", x, 6, dtype="int8", relu=False), b.dwconv("dw", x, dtype="int8", relu=False),
            b.conv("pw", x, 5, kernel=(1, 1), dtype="int8", relu=False), b.avgpool("avg", x, (3, 3), (1, 1), (1, 1, 1, 1)),
            b.add("add", x, y, dtype="int8", relu=False),
            b.conv("conv5", x, 4, kernel=(5, 5), stride=(2, 2), dtype="int8", relu=False),
            b.conv("conv3b", y, 3, stride=(2, 1), dtype="int8", relu=False), b.linear("fc", x, 7, dtype="int8", relu=False)]
    graph = b.build(outs, {})
    shifts = dict(zip(FORCED, range(24, 32))) if kind == "high" else {name: 0 for name in ("x", "y", *FORCED)}
    for layer in graph.layers:
        if layer.name in shifts:
            _force_shift(graph, layer, shifts[layer.name])
    return graph


@pytest.fixture(scope="module", params=["high", "zero"])
def case(request):
    graph = shift_graph(request.param)
    return request.param, graph, frames(graph, 6, seed=5)


def test_forced_shifts_meet_the_bound_and_outputs_vary(case):
    kind, graph, images = case
    assert proof_problem(graph) is None
    shifts = {layer.name: layer.shift for layer in graph.layers}
    assert [shifts[n] for n in FORCED] == (list(range(24, 32)) if kind == "high" else [0] * 8)
    assert kind == "high" or shifts["x"] == shifts["y"] == 0
    out = sim.simulate(graph, images)
    for layer in graph.layers:
        assert len(np.unique(out[layer.output])) > 1, f"{layer.name} (shift {layer.shift}) is constant"


def test_onnxruntime_matches_at_every_shift(case, tmp_path):
    _, graph, images = case
    graph.to_onnx(tmp_path / "m.q.onnx")
    rep = run_verification(graph, images, get_backend("onnx"), {"onnx_path": str(tmp_path / "m.q.onnx")}, progress=False)
    assert rep.ok, rep.mismatch_line()


@pytest.mark.parametrize("backend", ["host", "rv32"])
def test_c_matches_at_every_shift(case, backend, tmp_path):
    missing = [t for t in cbuild.TOOLS[backend] if shutil.which(t) is None]
    if missing and os.environ.get("CI") == "true":
        pytest.fail(f"CI: {missing} missing (make setup installs them)")
    if missing:
        pytest.skip(f"needs {missing}")
    _, graph, images = case
    project = make_project(tmp_path / "p", graph, {"l1": "8k"})  # several tiles per layer
    build_shared(project, backend)
    rep, _ = run_and_compare(project, backend, graph, images)
    assert rep.ok, rep.mismatch_line()
