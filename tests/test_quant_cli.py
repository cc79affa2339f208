"""`d2d-deploy quantize`: outputs, the user errors (exit 2, one line, nothing written), the
Python API, the --model path for arbitrary networks, and a QAT smoke run."""
import json
import textwrap

import numpy as np
import pytest
import torch

import d2d_deploy
from d2d_deploy import sim
from d2d_drone.models import FCNN, Frontnet, save_checkpoint
from d2d_deploy.onnx_io import read_onnx
from cli_runner import run_cli

USER_NETS = textwrap.dedent('''
    import torch
    from torch import nn

    class Small(nn.Module):
        def __init__(self, dilation=1):
            super().__init__()
            self.blocks = nn.Sequential(nn.Conv2d(3, 5, 3, padding=1), nn.BatchNorm2d(5), nn.ReLU(),
                                        nn.Conv2d(5, 4, 3, padding=dilation, dilation=dilation))
            self.fc = nn.Linear(4 * 9 * 11, 2)

        def forward(self, x):
            return self.fc(torch.flatten(self.blocks(x), 1))

    def small():
        torch.manual_seed(0)
        return Small()

    def dilated():
        return Small(dilation=2)

    def sigmoid_net():
        return nn.Sequential(nn.Conv2d(3, 4, 3), nn.Sigmoid(), nn.Conv2d(4, 2, 1))

    def not_a_module():
        return 42
''')


@pytest.fixture
def user_nets(tmp_path, monkeypatch, request):
    """A user module importable from the cwd, with a name unique to the test."""
    name = f"usernets_{request.node.name.replace('[', '_').replace(']', '').replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(USER_NETS)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


@pytest.fixture
def fcnn_ckpt(tmp_path):
    path = tmp_path / "fcnn.pt"
    save_checkpoint(FCNN(), path)
    return path


def test_quantize_writes_onnx_and_report(monkeypatch, capsys, tmp_path, fcnn_ckpt):
    out, rep = tmp_path / "m.q.onnx", tmp_path / "quant.json"
    code, stdout, _ = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", fcnn_ckpt, "--calib", "random",
                              "--calib-frames", 8, "--out", out, "--report", rep, "--quiet")
    assert code == 0
    graph = read_onnx(out)
    assert graph.outputs == ["head", "decode"] and [layer.name for layer in graph.layers][-1] == "decode"
    report = json.loads(rep.read_text())
    conv1 = next(e for e in report["layers"] if e["name"] == "conv1")
    assert conv1["out_dtype"] == "uint8" and conv1["clamp"] == [0, 255]
    assert 0 < conv1["int32_bound"] < 2**31 and conv1["int32_margin_bits"] > 0
    assert report["meta"]["calibration"] == {"method": "minmax", "frames": 8, "source": "random uint8 frames (seed 0)"}
    assert "int32 bound holds on every layer" in stdout
    # the written graph is the one the simulator runs (the ONNX round trip is H4's; here: it is usable)
    assert sim.simulate(graph, np.zeros((1, 160, 160, 1), np.uint8))["decode"].shape == (1, 4)


def test_user_model_via_factory_and_python_api(monkeypatch, capsys, tmp_path, user_nets):
    out = tmp_path / "small.q.onnx"
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--model", f"{user_nets}:small", "--input-shape", "3,9,11",
                           "--calib", "random", "--calib-frames", 8, "--out", out, "--quiet")
    assert code == 0, err
    graph = read_onnx(out)
    assert [(layer.name, layer.op) for layer in graph.layers] == [("blocks.0", "conv"), ("blocks.3", "conv"),
                                                                  ("fc", "linear")]
    assert graph.tensor("blocks.3").dtype == "int8" and graph.tensor("fc").shape == (1, 1, 2)
    # a state_dict checkpoint for the factory's model, and the same through the Python API
    module = __import__(user_nets)
    state = tmp_path / "state.pt"
    torch.save(module.small().state_dict(), state)
    api_graph = d2d_deploy.quantize(str(state), "random", model_spec=f"{user_nets}:small", input_shape=(3, 9, 11),
                                    calib_frames=8, progress=False)
    assert np.array_equal(api_graph.layer("fc").weight, graph.layer("fc").weight)


def test_frontnet_is_quantized_on_its_crop(tmp_path):
    from d2d_drone.data import render_frames

    model = Frontnet().eval()
    frames = render_frames(4, seed=1, progress=False).image
    graph = d2d_deploy.quantize(model, frames, progress=False)
    assert graph.tensor("input").shape == (96, 160, 1)
    assert graph.meta["input_crop"] == {"frame_hw": [160, 160], "top": 32, "left": 0}
    assert graph.tensor("fc").shape == (1, 1, 4)


def _assert_error(code, stdout, err, *needles):
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.mark.parametrize("case", ["dilation", "sigmoid", "bad_spec", "no_module", "not_module", "bad_shape",
                                  "empty_calib", "other_arch", "missing_ckpt", "bad_state"])
def test_user_errors_exit_2_with_one_line_and_write_nothing(monkeypatch, capsys, tmp_path, user_nets, case):
    out, rep = tmp_path / "o.q.onnx", tmp_path / "o.json"
    common = ["--calib", "random", "--calib-frames", 4, "--out", out, "--report", rep, "--quiet"]
    model = ["--input-shape", "3,9,11"]
    fr = tmp_path / "frontnet.pt"
    save_checkpoint(Frontnet(), fr)
    bad_state = tmp_path / "bad_state.pt"
    torch.save({"nope": torch.zeros(1)}, bad_state)
    args, needles = {
        "dilation": (["--model", f"{user_nets}:dilated", *model],
                     ["layer 'blocks.3' (Conv2d): dilation 2 is not supported; supported: 1"]),
        "sigmoid": (["--model", f"{user_nets}:sigmoid_net", *model], ["layer '1' (Sigmoid): module Sigmoid"]),
        "bad_spec": (["--model", "no_colon_here", *model], ["--model 'no_colon_here': expected package.module:factory"]),
        "no_module": (["--model", "surely_missing_mod:f", *model], ["cannot import module 'surely_missing_mod'"]),
        "not_module": (["--model", f"{user_nets}:not_a_module", *model], ["returned int, not a torch nn.Module"]),
        "bad_shape": (["--model", f"{user_nets}:small", "--input-shape", "3,x,11"], ["--input-shape '3,x,11'"]),
        "empty_calib": (["--model", f"{user_nets}:small", *model, "--calib-frames", 0], ["calibration set is empty"]),
        "other_arch": (["--checkpoint", fr, "--arch", "fcnn"], ["arch is 'frontnet', expected 'fcnn'"]),
        "missing_ckpt": (["--checkpoint", tmp_path / "nope.pt"], ["nope.pt': no such file"]),
        "bad_state": (["--model", f"{user_nets}:small", "--checkpoint", bad_state, *model],
                      ["state_dict does not fit"]),
    }[case]
    code, stdout, err = run_cli(monkeypatch, capsys, "quantize", *common, *args)
    _assert_error(code, stdout, err, *needles)
    assert not out.exists() and not rep.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".o.")] == []  # no temp left behind


def test_empty_calibration_file_is_an_error(monkeypatch, capsys, tmp_path, fcnn_ckpt):
    from d2d_drone.data import render_frames, save_dataset

    empty = tmp_path / "empty.h5"
    save_dataset(render_frames(0, seed=0, progress=False), empty)
    out = tmp_path / "x.q.onnx"
    code, stdout, err = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", fcnn_ckpt, "--calib", empty,
                                "--out", out, "--quiet")
    _assert_error(code, stdout, err, "empty.h5", "no training frames to calibrate on")
    assert not out.exists()


def test_calibration_frames_smaller_than_the_input_are_an_error(tmp_path):
    from d2d_deploy.errors import DataError

    with pytest.raises(DataError, match=r"frames are 20x20x1 \(HxWxC\) but the model input is 160x160x1"):
        d2d_deploy.quantize(FCNN(), np.zeros((2, 20, 20), np.uint8), progress=False)


@pytest.mark.slow
def test_qat_fine_tunes_and_rederives(tmp_path):
    from d2d_drone.data import render_frames
    from d2d_deploy.quant import quantize_model

    data = render_frames(32, seed=2, progress=False)
    torch.manual_seed(0)
    model = FCNN().eval()
    result = quantize_model(model, data.image[:8], qat_epochs=1, qat_data=data, qat_lr=1e-3, progress=False)
    assert result.ptq_proofs is not None and "qat" in result.report
    qat_w = result.graph.layer("conv1").weight
    ptq_w = result.ptq_proofs["conv1"].w_q.transpose(0, 2, 3, 1)
    assert not np.array_equal(qat_w, ptq_w)  # the weights moved and the integers were re-derived
    frames = data.image[:4, ..., None]
    assert np.array_equal(sim.simulate(result.graph, frames)["head"], result.qnet.run_int(frames)["head"])


def test_random_init_factory_is_repeatable_for_a_seed(monkeypatch, capsys, tmp_path):
    """`--model` without a state_dict (make budget, make host-test): the factory's random init follows --seed."""
    outs = {}
    for run, seed in (("a", 0), ("b", 0), ("c", 1)):
        # the global torch RNG is in a different state each time, as in two separate processes
        torch.manual_seed(1000 + ord(run))
        outs[run] = tmp_path / f"{run}.q.onnx"
        code, _, err = run_cli(monkeypatch, capsys, "quantize", "--model", "d2d_drone.models.fcnn:FCNN", "--calib",
                               "random", "--calib-frames", 2, "--seed", seed, "--out", outs[run], "--quiet")
        assert code == 0, err
    weights = {run: read_onnx(path).layer("conv2").weight for run, path in outs.items()}
    assert np.array_equal(weights["a"], weights["b"])
    assert not np.array_equal(weights["a"], weights["c"])
