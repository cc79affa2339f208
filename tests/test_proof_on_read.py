"""The int32 proof is re-derived wherever a model is read: a .q.onnx whose stored integers break
|kappa| * max|acc| + |lambda| < 2^31 is refused by report, codegen and verify (exit 2, one line
naming layer, channel and bound), and an overflow the simulator sees is a model error (exit 2),
not a verification mismatch (exit 1)."""
from __future__ import annotations

import numpy as np
import pytest

from d2d_deploy import sim
from d2d_deploy.errors import ModelError
from d2d_deploy.onnx_io import read_onnx
from d2d_deploy.proof import proof_problem
import random_graphs as testing
from cli_runner import run_cli


def _violating_graph():
    """The FCNN-like graph with conv2's channel 5 weights all 127: max|acc| = 255 * 127 * 72,
    and a kappa that keeps the other channels' products below 2^31 breaks this one's."""
    graph = testing.fcnn_like_graph(seed=0)
    layer = graph.layer("conv2")
    layer.weight = layer.weight.copy()
    layer.weight[5] = 127
    layer.kappa = layer.kappa.copy()
    layer.kappa[5] = 2000  # 2000 * 255 * 127 * 72 = 4.66e9 > 2^31
    return graph


def test_the_reader_refuses_a_model_that_breaks_the_bound(tmp_path):
    graph = _violating_graph()
    assert testing.fcnn_like_graph(seed=0) is not None and proof_problem(testing.fcnn_like_graph(seed=0)) is None
    path = tmp_path / "bad.q.onnx"
    graph.to_onnx(path)
    with pytest.raises(ModelError) as err:
        read_onnx(path)
    msg = str(err.value)
    bound = 2000 * 255 * 127 * 72 + abs(int(graph.layer("conv2").lambda_[5]))
    assert "layer 'conv2': channel 5:" in msg and f"{bound:,}" in msg and "2^31" in msg


@pytest.mark.parametrize("command", [["report"], ["codegen", "--out", "{tmp}/gen"],
                                     ["verify", "--backend", "onnx", "--inputs", "2"]])
def test_report_codegen_verify_exit_2_with_one_line(tmp_path, monkeypatch, capsys, command):
    path = tmp_path / "bad.q.onnx"
    _violating_graph().to_onnx(path)
    args = [command[0], path] + [a.format(tmp=tmp_path) for a in command[1:]]
    code, out, err = run_cli(monkeypatch, capsys, *args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "layer 'conv2': channel 5:" in lines[0]
    assert not (tmp_path / "gen").exists()


def test_a_simulator_overflow_is_a_model_error_exit_2(monkeypatch, capsys, tmp_path):
    graph = testing.fcnn_like_graph(seed=0)
    graph.to_onnx(tmp_path / "ok.q.onnx")

    def overflowing(graph, images):
        raise sim.Int32OverflowError("conv3", "kappa*acc", 2**31)

    monkeypatch.setattr("d2d_deploy.verify.ladder.simulate", overflowing)
    code, out, err = run_cli(monkeypatch, capsys, "verify", tmp_path / "ok.q.onnx", "--inputs", "1")
    assert code == 2 and "MISMATCH" not in err
    assert err.strip().splitlines()[-1].startswith("error: layer 'conv3': |kappa*acc| reaches 2147483648")


def test_the_bound_is_the_quantizers(tmp_path):
    """A quantized network passes the read-time proof with the margin quant.json records."""
    import torch
    from torch import nn

    from d2d_deploy import quantize

    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(2, 6, 3, padding=1), nn.ReLU(), nn.Conv2d(6, 4, 3)).eval()
    graph = quantize(net, calib="random", input_shape=(2, 12, 10), calib_frames=4, progress=False)
    graph.to_onnx(tmp_path / "q.onnx")
    back = read_onnx(tmp_path / "q.onnx")
    assert proof_problem(back) is None
    np.testing.assert_array_equal(back.layers[0].kappa, graph.layers[0].kappa)
