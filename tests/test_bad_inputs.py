"""No bad input passes in silence: each case is one `error:` line naming the culprit, exit 2,
before the work starts and with nothing written. The cases (README "Reliability"):
NaN/Inf weights and BatchNorm statistics, NaN/Inf labels, unwritable outputs of every command,
a wrong --input-shape, a two-input model, --eval-data without the FCNN decode, every FCNN model
flag, a too-small L1 (the whole network's minimum in one run), click usage errors; and the
pool + activation rule of SUPPORTED_OPS.md (MaxPool2d followed by ReLU6, ReLU of a signed
max pool) which is accepted and exact.
"""
from __future__ import annotations

import textwrap

import numpy as np
import pytest
import torch
from torch import nn

from d2d_deploy import quantize, sim
from d2d_drone.data import load_dataset, render_frames, save_dataset
from d2d_deploy.errors import DataError, UnsupportedError
from d2d_drone.models import FCNN, save_checkpoint
from d2d_deploy.quant.capture import capture
from cli_runner import run_cli

UNWRITABLE = "/proc"  # creating a file in /proc fails, for root too

NETS = textwrap.dedent('''
    import torch
    from torch import nn

    class Small(nn.Module):
        def __init__(self):
            super().__init__()
            self.c = nn.Conv2d(3, 4, 3)

        def forward(self, x):
            return self.c(x)

    class Two(nn.Module):
        def __init__(self):
            super().__init__()
            self.c = nn.Conv2d(3, 4, 3)

        def forward(self, x, y):
            return self.c(x) + self.c(y)

    def small():
        return Small()

    def two():
        return Two()
''')


def one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def nets(tmp_path, monkeypatch, request):
    name = f"badnets_{request.node.name.replace('[', '_').replace(']', '').replace('-', '_').replace('.', '_')}"
    (tmp_path / f"{name}.py").write_text(NETS)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    path = tmp_path_factory.mktemp("bad_data") / "d.h5"
    save_dataset(render_frames(6, 0, progress=False), path)
    return path


def _tiny():
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(2, 4, 3), nn.BatchNorm2d(4), nn.ReLU(), nn.Conv2d(4, 3, 1)).eval()


@pytest.mark.parametrize("tensor,value", [("0.weight", float("nan")), ("0.bias", float("inf")),
                                          ("1.running_var", float("nan")), ("1.running_mean", -float("inf")),
                                          ("3.weight", float("nan"))])
def test_non_finite_weights_and_bn_statistics_name_the_tensor(tensor, value):
    model = _tiny()
    with torch.no_grad():
        model.state_dict()[tensor].view(-1)[1] = value
    with pytest.raises(UnsupportedError, match=rf"tensor '{tensor}' holds 1 NaN/Inf value"):
        quantize(model, calib="random", input_shape=(2, 8, 8), calib_frames=2, progress=False)


def _corrupt(path, field: str, row: int, value: float) -> None:
    """A dataset file with one non-finite label (save_dataset itself refuses to write one)."""
    import h5py

    save_dataset(render_frames(4, 0, progress=False), path)
    with h5py.File(path, "r+") as f:
        data = f[field][()]
        data[row] = value
        f[field][...] = data


@pytest.mark.parametrize("field", ["distance", "proj_u", "pose_rel"])
def test_non_finite_labels_name_the_field(tmp_path, field):
    _corrupt(tmp_path / "nan.h5", field, 2, np.nan)
    with pytest.raises(DataError, match=rf"field '{field}' holds NaN or Inf \(1 row\(s\), first at row 2\)"):
        load_dataset(tmp_path / "nan.h5")
    ds = render_frames(4, 0, progress=False)
    getattr(ds, field)[1] = np.inf
    with pytest.raises(DataError, match=rf"field '{field}' holds NaN or Inf"):
        save_dataset(ds, tmp_path / "inf.h5")
    assert not (tmp_path / "inf.h5").exists()


def test_train_and_evaluate_refuse_nan_labels(tmp_path, monkeypatch, capsys):
    _corrupt(tmp_path / "nan.h5", "distance", 0, np.inf)
    code, _, err = run_cli(monkeypatch, capsys, "train", "--arch", "fcnn", "--data", tmp_path / "nan.h5",
                           "--epochs", 1, "--out", tmp_path / "m.pt")
    assert code == 2 and "field 'distance' holds NaN or Inf" in one_error_line(err)
    save_checkpoint(FCNN(), tmp_path / "f.pt")
    code, _, err = run_cli(monkeypatch, capsys, "evaluate", "--checkpoint", tmp_path / "f.pt", "--data", tmp_path / "nan.h5")
    assert code == 2 and "field 'distance'" in one_error_line(err)
    assert not (tmp_path / "m.pt").exists()


def test_unwritable_outputs_fail_first_in_one_line(tmp_path, monkeypatch, capsys, dataset):
    save_checkpoint(FCNN(), tmp_path / "f.pt")
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", tmp_path / "f.pt", "--calib", "random",
                           "--calib-frames", 2, "--quiet", "--out", tmp_path / "m.q.onnx", "--report", f"{UNWRITABLE}/q.json")
    assert code == 2 and f"--report '{UNWRITABLE}/q.json': cannot write in '/proc'" in one_error_line(err)
    assert not (tmp_path / "m.q.onnx").exists()
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", tmp_path / "f.pt", "--calib", "random",
                           "--calib-frames", 2, "--quiet", "--out", tmp_path / "m.q.onnx")
    assert code == 0
    model = tmp_path / "m.q.onnx"
    cases = [
        ("report", [model, "--json", f"{UNWRITABLE}/r.json"], "--json"),
        ("report", [model, "--plots", f"{UNWRITABLE}/plots"], "--plots"),
        ("codegen", [model, "--out", f"{UNWRITABLE}/gen"], "--out"),
        ("verify", [model, "--inputs", 1, "--json", f"{UNWRITABLE}/v.json"], "--json"),
        ("synth", ["--n", 2, "--out", f"{UNWRITABLE}/s.h5"], "--out"),
        ("train", ["--arch", "fcnn", "--data", dataset, "--epochs", 1, "--out", f"{UNWRITABLE}/m.pt"], "--out"),
        ("evaluate", ["--checkpoint", tmp_path / "f.pt", "--data", dataset, "--plots", f"{UNWRITABLE}/p"], "--plots"),
    ]
    for command, args, flag in cases:
        code, out, err = run_cli(monkeypatch, capsys, command, *args)
        line = one_error_line(err)
        assert code == 2 and f"{flag} '{UNWRITABLE}" in line and "cannot write in" in line, (command, err)
        assert "training" not in err and "verify" not in out  # refused before the work


def test_wrong_input_shape_and_two_inputs_state_the_rule(nets, monkeypatch, capsys, tmp_path):
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--model", f"{nets}:small", "--input-shape", "1,16,16",
                           "--calib", "random", "--out", tmp_path / "a.onnx")
    line = one_error_line(err)
    assert code == 2 and "cannot run on input 1,16,16 (C,H,W)" in line and "--input-shape" in line
    assert line.endswith("to have 3 channels, but got 1 channels instead")  # torch's reason, not cut off
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--model", f"{nets}:two", "--input-shape", "3,16,16",
                           "--calib", "random", "--out", tmp_path / "a.onnx")
    assert code == 2 and "forward takes 2 required input(s) (x, y): the model must take exactly one image" \
        in one_error_line(err)
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--model", f"{nets}:small", "--input-shape", "3,16,16",
                           "--calib", "random", "--eval-data", tmp_path / "none.h5", "--out", tmp_path / "a.onnx")
    assert code == 2 and "--eval-data: the float vs int8 accuracy table is defined for the FCNN" in one_error_line(err)
    assert not (tmp_path / "a.onnx").exists()


@pytest.mark.parametrize("flags", [["--input-size", "0"], ["--input-size", "12"], ["--width", "nan"],
                                   ["--width", "1e9"], ["--width", "0"], ["--width", "-1"], ["--width", "inf"]])
def test_info_model_flags_are_validated(monkeypatch, capsys, flags):
    code, out, err = run_cli(monkeypatch, capsys, "info", *flags)
    assert code == 2 and flags[0] in one_error_line(err) and out == ""


def test_train_width_is_validated_before_the_data_is_read(monkeypatch, capsys, tmp_path):
    code, _, err = run_cli(monkeypatch, capsys, "train", "--arch", "fcnn", "--data", tmp_path / "missing.h5",
                           "--epochs", 1, "--width", "nan", "--out", tmp_path / "m.pt")
    assert code == 2 and "--width" in one_error_line(err) and "missing.h5" not in err


@pytest.mark.parametrize("args", [["report"], ["report", "m.onnx", "--l1", "foo"], ["nosuch"],
                                  ["verify", "m.onnx", "--inputs", "0"], ["quantize", "--calib", "random"]])
def test_usage_errors_are_one_error_line(monkeypatch, capsys, args):
    code, _, err = run_cli(monkeypatch, capsys, *args)
    assert code == 2 and "Usage:" not in err and one_error_line(err)


def test_l1_too_small_names_the_whole_networks_minimum(tmp_path, monkeypatch, capsys):
    import random_graphs as testing

    graph = testing.fcnn_like_graph(seed=0)
    graph.to_onnx(tmp_path / "m.q.onnx")
    code, _, err = run_cli(monkeypatch, capsys, "report", tmp_path / "m.q.onnx", "--l1", 300)
    line = one_error_line(err)
    assert code == 2 and "is too small for 4 of 7 layers; the whole network needs >= " in line
    needed = int(line.split("(--l1 ")[1].split(")")[0])
    code, _, err = run_cli(monkeypatch, capsys, "report", tmp_path / "m.q.onnx", "--l1", needed)
    assert code == 0, err
    code, _, err = run_cli(monkeypatch, capsys, "report", tmp_path / "m.q.onnx", "--l1", needed - 1)
    assert code == 2 and "is too small for 1 of 7 layers" in one_error_line(err)


class PoolAct(nn.Module):
    def __init__(self, act: nn.Module, pre: nn.Module | None = None, skip: bool = False):
        super().__init__()
        self.c, self.pre, self.p, self.act = nn.Conv2d(2, 4, 3, padding=1), pre or nn.Identity(), nn.MaxPool2d(2), act
        self.h, self.skip = nn.Conv2d(4, 3, 1), skip

    def forward(self, x):
        y = self.pre(self.c(x))
        z = self.h(self.act(self.p(y)))
        return (z, y) if self.skip else z


@pytest.mark.parametrize("act,pre", [(nn.ReLU6(), None), (nn.ReLU(), None), (nn.ReLU6(), nn.ReLU())],
                         ids=["relu6-after-pool", "relu-after-signed-pool", "relu6-after-unsigned-pool"])
def test_maxpool_then_activation_is_supported_and_exact(act, pre, tmp_path):
    torch.manual_seed(0)
    model = PoolAct(act, pre).eval()
    graph = quantize(model, calib="random", input_shape=(2, 10, 12), calib_frames=16, progress=False)
    conv = graph.layer("c")
    cap = 6.0 if isinstance(act, nn.ReLU6) else None
    assert conv.out_lo == 0 and graph.tensor("p").dtype == "uint8"
    x = np.random.default_rng(1).integers(0, 256, (4, 10, 12, 2), dtype=np.uint8)
    y = sim.simulate(graph, x)["p"] * graph.tensor("p").scale  # dequantized pool output
    with torch.no_grad():
        want = model.act(model.p(model.pre(model.c(torch.from_numpy(x).permute(0, 3, 1, 2).double().float() / 255))))
    want = want.permute(0, 2, 3, 1).numpy()
    if cap:
        assert want.max() <= cap
    assert np.abs(y - want).max() <= 2 * graph.tensor("p").scale  # the float model, up to quantization
    from d2d_deploy.verify import get_backend, run_verification

    graph.to_onnx(tmp_path / "m.q.onnx")
    rep = run_verification(graph, x, get_backend("onnx"), {"onnx_path": str(tmp_path / "m.q.onnx")}, progress=False)
    assert rep.ok


def test_clamp_before_maxpool_is_refused_when_the_pool_input_has_another_reader():
    model = PoolAct(nn.ReLU6(), skip=True).eval()
    with pytest.raises(UnsupportedError, match=r"\(ReLU6\): ReLU/ReLU6 must directly follow"):
        capture(model, (2, 10, 12))
