"""The like-for-like accuracy table: the integer decode of float maps against the simulator,
the paired bootstrap against cases with a known answer, and calibration on exactly the
frames `d2d-deploy train` trains on."""
import json

import numpy as np
import onnx
import pytest
import torch

from d2d_deploy import sim
from d2d_drone.bootstrap import paired_differences
from d2d_drone.data import render_frames, save_dataset
from d2d_drone.models import FCNN, save_checkpoint
from d2d_deploy.quant import quantize_model
from d2d_deploy.quant.api import calibration_frames
from d2d_deploy.quant.int_decode import decode_units, head_grid, integer_decode, quantize_head
from d2d_drone.training_split import split_of_checkpoint
from d2d_drone.train import split_train_val
from cli_runner import run_cli


# ---------------------------------------------------------------------------------------------
# the integer decode of float maps is the simulator's decode
@pytest.fixture(scope="module")
def fcnn_graph_and_frames():
    """A random FCNN whose head logits spread over about +-4 standard units (beyond the +-6.24 cap)."""
    torch.manual_seed(1)
    model = FCNN()
    frames = render_frames(24, seed=7, progress=False).image
    x = torch.from_numpy(frames[:, None].astype(np.float32) / 255)
    with torch.no_grad():
        model.train()
        model(x)  # BN statistics of these frames
        model.eval()
        logits = model(x)
        gain = 4.0 / logits.std(dim=(0, 2, 3))
        model.head.weight.mul_(gain[:, None, None, None])
        model.head.bias.copy_((model.head.bias - logits.mean(dim=(0, 2, 3))) * gain + torch.tensor([-3.0, 0.0, 0.0]))
    graph = quantize_model(model, frames[:16], progress=False).graph
    return graph, frames[16:, ..., None]


def test_integer_decode_of_representable_float_maps_equals_the_simulator(fcnn_graph_and_frames):
    graph, frames = fcnn_graph_and_frames
    values = sim.simulate(graph, frames)
    head = values["head"]  # int8 [N, h, w, 3]
    assert (head.min(axis=(0, 1, 2)) == -128).all() and (head.max(axis=(0, 1, 2)) == 127).all()  # clamped both ways
    scale = head_grid(graph)[0]
    logits = (head.transpose(0, 3, 1, 2) * scale).astype(np.float32)  # what torch would hand over, NCHW
    assert np.array_equal(quantize_head(logits, graph), head)
    got = integer_decode(logits, graph)
    want = decode_units(values["decode"])
    for k in ("u", "v", "d", "led"):
        assert np.array_equal(got[k], want[k]), k
    # a float map within half an LSB of the code is the same code: the same outputs
    jitter = np.random.default_rng(0).uniform(-0.45, 0.45, logits.shape) * scale
    assert all(np.array_equal(integer_decode(logits + jitter, graph)[k], want[k]) for k in want)


def test_quantize_head_clamps_like_the_head_layer(fcnn_graph_and_frames):
    graph, _ = fcnn_graph_and_frames
    scale, lo, hi = head_grid(graph)
    head = next(layer for layer in graph.layers if layer.output == "head")
    assert (lo, hi) == (head.out_lo, head.out_hi) == (-128, 127)
    logits = np.zeros((1, 3, 20, 20))
    logits[0, 0, 0, 0], logits[0, 0, 0, 1] = 100.0, -100.0
    q = quantize_head(logits, graph)
    assert q[0, 0, 0, 0] == hi and q[0, 0, 1, 0] == lo and (q[0, 1:, :, :] == 0).all()


def test_float_sigmoid_of_the_int8_maps_is_the_pitfall_the_metadata_names(fcnn_graph_and_frames):
    """One target cell at the top code, the background at the bottom one (the capped range)."""
    from d2d_drone.accuracy import float_decode
    from d2d_deploy.quant.int_decode import decode_int8_maps

    graph, _ = fcnn_graph_and_frames
    scale, lo, hi = head_grid(graph)
    maps = np.full((1, 20, 20, 3), lo, np.int64)
    maps[0, 2, 3] = hi
    assert decode_int8_maps(maps, graph)["u"][0] == 8 * 3 + 3.5  # the cell centre: the background weighs 0
    background = 1 / (1 + np.exp(-lo * scale))
    assert 1e-3 < background < 3e-3  # what a float sigmoid leaves each background cell
    float_u = float_decode(maps.transpose(0, 3, 1, 2) * scale, 5.0, 8)["u"][0]
    assert float_u - 27.5 > 10  # pixels: pulled towards the map centre


# ---------------------------------------------------------------------------------------------
# the paired bootstrap
def _mean_scores(columns: dict[str, np.ndarray]):
    return lambda idx: {name: {"mean": float(x[idx].mean())} for name, x in columns.items()}


def test_bootstrap_of_a_constant_paired_shift_is_that_shift_exactly():
    x = np.random.default_rng(1).normal(0, 1, 500)
    out = paired_differences(_mean_scores({"a": x, "b": x + 0.25}), 500, [("a", "b")], resamples=300, seed=2)
    m = out[0]["metrics"]["mean"]
    # paired: every resample sees the same frames in both columns, so the difference never moves;
    # an unpaired bootstrap would give an interval about +-0.12 wide here
    assert m["diff"] == pytest.approx(0.25) and m["lo"] == pytest.approx(0.25) and m["hi"] == pytest.approx(0.25)
    assert m["within_noise"] is False and out[0]["a"] == "a" and out[0]["b"] == "b"


def test_bootstrap_interval_of_a_difference_of_means_matches_the_normal_theory():
    n = 4000
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, n), rng.normal(0, 1, n)  # independent columns: var(mean b - mean a) = 2 / n
    out = paired_differences(_mean_scores({"a": a, "b": b}), n, [("a", "b")], resamples=2000, seed=4)
    m = out[0]["metrics"]["mean"]
    diff = float(b.mean() - a.mean())
    sd = np.sqrt((a.var() + b.var()) / n)  # the plug-in standard error of the difference
    assert m["diff"] == pytest.approx(diff)
    assert m["lo"] == pytest.approx(diff - 1.96 * sd, abs=0.15 * 1.96 * sd)
    assert m["hi"] == pytest.approx(diff + 1.96 * sd, abs=0.15 * 1.96 * sd)
    assert m["within_noise"] is (m["lo"] <= 0 <= m["hi"])


def test_bootstrap_is_seeded_and_counts_undefined_resamples():
    x = np.arange(10.0)

    def score(idx):  # undefined (NaN) whenever frame 0 is missing from the resample
        return {"a": {"m": 0.0}, "b": {"m": float(x[idx].mean()) if 0 in idx else float("nan")}}

    one = paired_differences(score, 10, [("a", "b")], resamples=200, seed=5)
    two = paired_differences(score, 10, [("a", "b")], resamples=200, seed=5)
    assert one == two
    undefined = one[0]["metrics"]["m"]["undefined_resamples"]
    assert 0.2 * 200 < undefined < 0.5 * 200  # P(frame 0 missing) = 0.9^10 = 0.35


# ---------------------------------------------------------------------------------------------
# calibration on the frames train.py trains on
def _numbered_dataset(n: int):
    """Rendered frames whose image i is filled with the value i: a frame is known by its pixels."""
    ds = render_frames(n, seed=11, progress=False)
    ds.image[:] = np.arange(n, dtype=np.uint8)[:, None, None]
    ds.split[:] = 0
    ds.split[[1, 4, 5, 9, 20, 33]] = 1  # validation frames among the first ones
    return ds


def test_calibration_uses_exactly_the_frames_train_trains_on(monkeypatch, capsys, tmp_path):
    import d2d_drone.commands.train as train_cmd

    data, ckpt = tmp_path / "train.h5", tmp_path / "fcnn.pt"
    ds = _numbered_dataset(40)
    save_dataset(ds, data)
    trained_on = {}
    original = train_cmd.train_model

    def recording(arch, dataset, *args, **kwargs):
        trained_on["ids"] = dataset.image[:, 0, 0].tolist()
        return original(arch, dataset, *args, **kwargs)

    monkeypatch.setattr(train_cmd, "train_model", recording)
    code, _, err = run_cli(monkeypatch, capsys, "train", "--arch", "fcnn", "--data", data, "--epochs", 1,
                           "--out", ckpt, "--batch", 64, "--seed", 3, "--val-frac", "0.25")
    assert code == 0, err
    val_ids = set(range(40)) - set(trained_on["ids"])
    assert {1, 4, 5, 9, 20, 33} < val_ids and len(val_ids) == 6 + round(0.25 * 34)

    split = split_of_checkpoint(ckpt)
    assert (split.val_frac, split.seed, split.recorded) == (0.25, 3, True)
    frames, source = calibration_frames(str(data), (1, 160, 160), None, 0, ckpt)
    assert frames[:, 0, 0, 0].tolist() == trained_on["ids"]  # all of them (fewer than 256), in file order
    assert "training frames" in source
    frames, _ = calibration_frames(str(data), (1, 160, 160), 8, 0, ckpt)
    assert frames[:, 0, 0, 0].tolist() == trained_on["ids"][:8]
    assert set(frames[:, 0, 0, 0].tolist()).isdisjoint(val_ids)


def test_quantize_cli_calibrates_on_the_training_split_only(monkeypatch, capsys, tmp_path):
    data, ckpt = tmp_path / "train.h5", tmp_path / "fcnn.pt"
    ds = _numbered_dataset(40)
    save_dataset(ds, data)
    save_checkpoint(FCNN(), ckpt)  # no training record: the training frames are split 0
    seen = {}
    import d2d_deploy.quant.calibrate as calibrate_pass  # the driver imports it when the pass runs
    original = calibrate_pass.calibrate

    def recording(qnet, frames, *args, **kwargs):
        seen["ids"] = frames[:, 0, 0, 0].tolist()
        return original(qnet, frames, *args, **kwargs)

    monkeypatch.setattr(calibrate_pass, "calibrate", recording)
    rep = tmp_path / "quant.json"
    code, _, err = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", ckpt, "--calib", data, "--calib-frames", 10,
                           "--out", tmp_path / "m.q.onnx", "--report", rep, "--quiet")
    assert code == 0, err
    train_ids = split_train_val(ds)[0].image[:, 0, 0].tolist()
    assert seen["ids"] == train_ids[:10] and not {1, 4, 5, 9}.intersection(seen["ids"])
    calibration = json.loads(rep.read_text())["meta"]["calibration"]
    assert calibration["frames"] == 10 and "none recorded with the model" in calibration["source"]


# ---------------------------------------------------------------------------------------------
# the table of `quantize --eval-data`, and the decoding rule in the model's metadata
def test_eval_data_prints_both_decodes_with_intervals_and_the_metadata_says_how_to_decode(monkeypatch, capsys,
                                                                                           tmp_path):
    data, ckpt = tmp_path / "test.h5", tmp_path / "fcnn.pt"
    save_dataset(render_frames(12, seed=3, progress=False), data)
    save_checkpoint(FCNN(), ckpt)
    out, rep = tmp_path / "m.q.onnx", tmp_path / "quant.json"
    code, stdout, err = run_cli(monkeypatch, capsys, "quantize", "--checkpoint", ckpt, "--calib", data,
                                "--out", out, "--report", rep, "--eval-data", data, "--quiet")
    assert code == 0, err
    report = json.loads(rep.read_text())
    accuracy = report["accuracy"]
    assert accuracy["frames"] == 12 and list(accuracy["decodes"]) == ["integer", "float"]
    for table in accuracy["decodes"].values():
        assert list(table["models"]) == ["float", "int8 PTQ"]
    pairs = [(d["a"]["decode"], d["a"]["model"], d["b"]["decode"], d["b"]["model"]) for d in accuracy["differences"]]
    assert ("integer", "float", "integer", "int8 PTQ") in pairs and ("float", "float", "integer", "float") in pairs
    assert accuracy["bootstrap"]["resamples"] == 1000
    assert "integer decode:" in stdout and "float decode:" in stdout and "| int8 PTQ - float (integer decode) |" in stdout
    rule = report["meta"]["decode"]["how_to_decode"]
    assert "float sigmoid" in rule and "0.0019" in rule
    props = {p.key: p.value for p in onnx.load(str(out)).metadata_props}
    decoding = json.loads(props["output_decoding"])
    assert decoding["head"]["how_to_decode"] == rule == decoding["decode"]["how_to_decode"]
