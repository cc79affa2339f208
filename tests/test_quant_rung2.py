"""Rung 2: the fake-quant torch network vs H4's numpy integer simulator, and the int32 bound
under adversarial inputs, for the FCNN and every network of the zoo.

The fake-quant network runs in float64, where every intermediate is an integer below 2^53, so
it must agree with the simulator on every element (the brief asks for <= 1 LSB and >= 99 %
identical; exact equality is asserted, and the looser numbers too, so a failure says how far).
"""
import numpy as np
import pytest
import torch

from d2d_deploy import sim
from d2d_drone.models import FCNN, decode_maps
from d2d_deploy.quant import quantize_model
from testnets import TEST_NETWORKS


def adversarial(h: int, w: int, c: int) -> np.ndarray:
    """All 0, all 255, 1-px and 8-px checkerboards (0/255), [4, H, W, C] uint8."""
    yy, xx = np.mgrid[:h, :w]
    fine = ((yy + xx) % 2 * 255).astype(np.uint8)
    coarse = (((yy // 8) + (xx // 8)) % 2 * 255).astype(np.uint8)
    frames = np.stack([np.zeros((h, w), np.uint8), np.full((h, w), 255, np.uint8), fine, coarse])
    return np.repeat(frames[..., None], c, axis=3)


def _compare(sim_out: dict, fq_out: dict) -> None:
    for name, fq in fq_out.items():
        ref = sim_out[name]
        assert ref.shape == fq.shape, name
        diff = np.abs(ref - fq)
        assert diff.max() <= 1, f"{name}: fake-quant differs from the simulator by {diff.max()} LSB"
        assert (diff == 0).mean() >= 0.99, f"{name}: only {(diff == 0).mean():.4f} identical"
        assert np.array_equal(ref, fq), f"{name}: {(diff != 0).sum()} elements differ by 1 LSB"


def _observed_t(layer, xs: list[np.ndarray]) -> np.ndarray:
    """|kappa * acc + lambda| per output channel, max over frames and positions (sim's accumulators)."""
    if layer.op == "add":
        t = np.int64(layer.kappa[0]) * xs[0] + np.int64(layer.kappa2[0]) * xs[1] + np.int64(layer.lambda_[0])
        return np.array([np.abs(t).max()])
    if layer.op == "conv":
        acc = sim.conv_acc(xs[0], layer.weight, layer.kernel, layer.stride, layer.pad)
    elif layer.op == "dwconv":
        acc = sim.dwconv_acc(xs[0], layer.weight, layer.kernel, layer.stride, layer.pad)
    elif layer.op == "linear":
        acc = sim.linear_acc(xs[0], layer.weight)
    else:
        acc = sim.window_sum(xs[0], layer.kernel, layer.stride, layer.pad)
    t = layer.kappa.astype(np.int64) * acc + layer.lambda_.astype(np.int64)
    return np.abs(t).reshape(-1, t.shape[-1]).max(axis=0)


def _check_bounds(result, frames: np.ndarray) -> dict[str, float]:
    values = sim.simulate(result.graph, frames)  # raises Int32OverflowError on any overflow
    entries = {e["name"]: e for e in result.report["layers"]}
    used = {}
    for layer in result.graph.layers:
        if layer.op in ("maxpool", "decode"):
            continue
        observed = _observed_t(layer, [values[n] for n in layer.inputs])
        bound = np.array(entries[layer.name]["int32_bound_per_channel"])
        assert (observed <= bound).all(), f"{layer.name}: observed {observed.max()} > recorded bound"
        assert entries[layer.name]["int32_bound"] < 2**31
        used[layer.name] = float(observed.max() / bound.max())
    return used


def _fcnn_with_bn_stats(frames: np.ndarray) -> FCNN:
    """A random-init FCNN whose BN statistics come from train-mode passes over the frames."""
    torch.manual_seed(0)
    model = FCNN()
    model.train()
    with torch.no_grad():
        x = torch.from_numpy(frames[:, None].astype(np.float32) / 255)
        for i in range(0, len(x), 8):
            model(x[i:i + 8])
    return model.eval()


@pytest.fixture(scope="module")
def fcnn_case():
    from d2d_drone.data import render_frames

    calib = render_frames(32, seed=5, progress=False).image
    test = render_frames(64, seed=6, progress=False).image
    model = _fcnn_with_bn_stats(calib)
    return model, quantize_model(model, calib, progress=False), test


def test_fcnn_fake_quant_equals_the_simulator_on_64_frames(fcnn_case):
    _, result, test = fcnn_case
    frames = np.concatenate([test[..., None], adversarial(160, 160, 1)])
    assert len(frames) == 68
    _compare(sim.simulate(result.graph, frames), result.qnet.run_int(frames))


def test_fcnn_integer_decode_matches_float_decoding_of_the_int8_maps(fcnn_case):
    _, result, test = fcnn_case
    out = sim.simulate(result.graph, test[:16, ..., None])
    scale = result.graph.tensor("head").scale
    logits = torch.from_numpy(out["head"].transpose(0, 3, 1, 2) * scale)
    ref = decode_maps(logits, d_max=5.0, cell_px=8)
    dec = out["decode"]
    assert np.abs(dec[:, 0] / 256 - ref["u"].numpy()).max() < 0.25  # px
    assert np.abs(dec[:, 1] / 256 - ref["v"].numpy()).max() < 0.25  # px
    assert np.abs(dec[:, 2] / 1000 - ref["d"].numpy()).max() < 0.03  # m
    assert np.abs(dec[:, 3] / 255 - ref["led"].numpy()).max() < 0.01
    assert result.graph.outputs == ["head", "decode"]


def test_fcnn_fake_quant_logits_stay_within_a_few_lsb_of_float(fcnn_case):
    model, result, test = fcnn_case
    x = torch.from_numpy(test[:16, None].astype(np.float32) / 255)
    with torch.no_grad():
        diff = (model(x) - result.qnet(x)).abs()
    lsb = result.graph.tensor("head").scale
    assert float(diff.max()) <= 4 * lsb and float(diff.mean()) <= 0.5 * lsb


def test_fcnn_int32_bound_holds_under_adversarial_inputs(fcnn_case):
    _, result, test = fcnn_case
    used = _check_bounds(result, np.concatenate([adversarial(160, 160, 1), test[:4, ..., None]]))
    assert set(used) == {"conv1", "conv2", "conv3", "conv4", "conv5", "head"}


@pytest.mark.parametrize("name", sorted(TEST_NETWORKS))
def test_zoo_fake_quant_equals_the_simulator(name):
    factory, (c, h, w) = TEST_NETWORKS[name]
    result = quantize_model(factory(0), "random", input_shape=(c, h, w), calib_frames=16, progress=False)
    rng = np.random.default_rng(3)
    frames = np.concatenate([rng.integers(0, 256, (6, h, w, c), dtype=np.uint8), adversarial(h, w, c)])
    _compare(sim.simulate(result.graph, frames), result.qnet.run_int(frames))
    _check_bounds(result, frames)


@pytest.mark.parametrize("method", ["percentile", "mse"])
def test_other_calibration_methods_stay_exact(method):
    factory, (c, h, w) = TEST_NETWORKS["residual"]
    result = quantize_model(factory(1), "random", input_shape=(c, h, w), calib_frames=16, method=method,
                            progress=False)
    frames = np.random.default_rng(4).integers(0, 256, (4, h, w, c), dtype=np.uint8)
    _compare(sim.simulate(result.graph, frames), result.qnet.run_int(frames))


def test_trained_fcnn_fake_quant_equals_the_simulator():
    """Trained weights (not random init), in CI: a small FCNN trained here for 3 epochs on 96
    rendered frames, so its BN statistics and weight spreads are those of training."""
    from d2d_drone.data import render_frames
    from d2d_drone.train import train_model

    ds = render_frames(128, seed=8, progress=False)
    model, history = train_model("fcnn", ds.subset(np.arange(96)), 3, lr=1e-2, batch=16, seed=0,
                                 config={"width": 0.5}, threads=1, progress=False)
    assert history[-1]["loss"] < history[0]["loss"]  # it learned: the weights are trained ones
    frames = ds.image[96:]
    result = quantize_model(model, frames[:16], progress=False)
    batch = np.concatenate([frames[16:, ..., None], adversarial(160, 160, 1)])
    _compare(sim.simulate(result.graph, batch), result.qnet.run_int(batch))
    _check_bounds(result, adversarial(160, 160, 1))
