"""Integer parameters: shift/kappa/lambda against closed forms computed here with Python ints,
the integer layer against the float layer, and the QuantizationErrors of impossible layers."""
import math
from fractions import Fraction

import numpy as np
import pytest
import torch
from torch import nn

from d2d_deploy import sim
from d2d_deploy.errors import QuantizationError
from d2d_deploy.quant.capture import capture
from d2d_deploy.quant.fakequant import QuantNet
from d2d_deploy.quant.lower import to_intgraph
from d2d_deploy.quant.int_params import derive_params

LIMIT = 2**31


class OneConv(nn.Module):
    def __init__(self, conv, relu=True):
        super().__init__()
        self.conv, self.relu = conv, relu

    def forward(self, x):
        y = self.conv(x)
        return torch.relu(y) if self.relu else y


def _qnet(model, shape, scales):
    qnet = QuantNet(capture(model, shape), model)
    qnet.set_scales(scales)
    return qnet


def _round_half_up(fr: Fraction) -> int:
    return math.floor(fr + Fraction(1, 2))


def _reference_conv_params(w: np.ndarray, b: np.ndarray, s_in: float, s_out: float, in_max: int):
    """The contract in exact rationals, channel by channel: the largest shift whose bound holds."""
    cout = w.shape[0]
    wq, mult, offs = [], [], []
    for c in range(cout):
        peak = Fraction(float(np.abs(w[c]).max()))
        s_w = Fraction(float(np.float64(peak) / 127))  # the float64 scale, as data
        wq.append([max(-127, min(127, _round_half_up(Fraction(float(v)) / s_w))) for v in w[c].ravel()])
        mult.append(Fraction(s_in) * s_w / Fraction(s_out))
        offs.append(Fraction(float(b[c])) / Fraction(s_out))
    best = None
    for shift in range(0, 31):
        kap = [_round_half_up(m * 2**shift) for m in mult]
        lam = [_round_half_up(o * 2**shift) + (2 ** (shift - 1) if shift else 0) for o in offs]
        bounds = [abs(k) * in_max * sum(abs(v) for v in q) + abs(lm) for k, q, lm in zip(kap, wq, lam)]
        if max(bounds) < LIMIT:
            best = (shift, kap, lam, bounds, wq)
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_conv_params_equal_the_exact_rational_reference(seed):
    torch.manual_seed(seed)
    conv = nn.Conv2d(2, 5, 3, padding=1)
    s_in, s_out = 1 / 255, 0.013 * (seed + 1)
    qnet = _qnet(OneConv(conv), (2, 7, 9), {"input": s_in, "conv": s_out})
    proof = derive_params(qnet)["conv"]
    w = conv.weight.detach().float().double().numpy()
    b = conv.bias.detach().float().double().numpy()
    shift, kap, lam, bounds, wq = _reference_conv_params(w, b, s_in, s_out, 255)
    assert proof.shift == shift
    assert proof.kappa.tolist() == kap
    assert proof.lambda_.tolist() == lam
    assert proof.bound.tolist() == bounds and proof.worst_bound == max(bounds) < LIMIT
    assert proof.w_q.reshape(5, -1).tolist() == wq


def test_int8_input_uses_128_and_the_shift_is_maximal():
    torch.manual_seed(5)
    model = nn.Sequential(nn.Conv2d(1, 3, 3), nn.Conv2d(3, 4, 3))  # the second conv reads int8
    qnet = _qnet(model, (1, 9, 9), {"input": 1 / 255, "0": 0.01, "1": 0.02})
    proofs = derive_params(qnet)
    p = proofs["1"]
    sum_abs = np.abs(p.w_q.astype(np.int64)).reshape(4, -1).sum(axis=1)
    assert p.max_abs_acc.tolist() == (128 * sum_abs).tolist()
    # one more bit of shift would break the bound on some channel (kappa/lambda computed here)
    s = p.shift
    w = model[1].weight.detach().double().numpy().reshape(4, -1)
    b = model[1].bias.detach().double().numpy()
    mult = 0.01 * (np.abs(w).max(axis=1) / 127) / 0.02
    kappa = np.floor(mult * 2.0 ** (s + 1) + 0.5)
    lam = np.floor(b / 0.02 * 2.0 ** (s + 1) + 0.5) + 2.0**s
    assert (np.abs(kappa) * 128 * sum_abs + np.abs(lam)).max() >= LIMIT


def test_requantized_conv_tracks_the_float_conv_within_one_lsb():
    """sim (integer) output vs round(float conv / s_out) on unclamped elements."""
    torch.manual_seed(7)
    conv = nn.Conv2d(3, 6, 3, 2, 1)
    model = OneConv(conv, relu=False).eval()
    s_out = 0.02
    qnet = _qnet(model, (3, 11, 13), {"input": 1 / 255, "conv": s_out})
    graph = to_intgraph(qnet, derive_params(qnet), {})
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (4, 11, 13, 3), dtype=np.uint8)
    y_int = sim.simulate(graph, images)["conv"]
    with torch.no_grad():
        y_float = model(torch.from_numpy(images.transpose(0, 3, 1, 2).astype(np.float32) / 255)).numpy()
    expect = np.floor(y_float.transpose(0, 2, 3, 1) / s_out + 0.5)
    inside = (expect > -128) & (expect < 127)
    assert inside.mean() > 0.9
    # weight rounding moves the result by a fraction of an LSB here; never by more than 1
    assert np.abs(y_int - expect)[inside].max() <= 1
    assert graph.tensor("conv").dtype == "int8" and graph.layer("conv").out_lo == -128


def test_add_and_avgpool_multipliers():
    class AddPool(nn.Module):
        def __init__(self):
            super().__init__()
            self.a, self.b = nn.Conv2d(1, 2, 3, padding=1), nn.Conv2d(1, 2, 3, padding=1)
            self.pool = nn.AvgPool2d(3, 2, 1)

        def forward(self, x):
            return self.pool(torch.relu(self.a(x) + self.b(x).relu()))

    scales = {"input": 1 / 255, "a": 0.01, "b": 0.003, "add": 0.017, "pool": 0.0071}
    qnet = _qnet(AddPool(), (1, 8, 8), scales)
    proofs = derive_params(qnet)
    add = proofs["add"]
    s = add.shift
    assert add.kappa.tolist() == [math.floor(0.01 / 0.017 * 2**s + 0.5)]
    assert add.kappa2.tolist() == [math.floor(0.003 / 0.017 * 2**s + 0.5)]
    assert add.lambda_.tolist() == [2 ** (s - 1)]
    # 'a' has no ReLU (int8: 128), 'b' has one (uint8: 255)
    assert add.worst_bound == add.kappa[0] * 128 + add.kappa2[0] * 255 + 2 ** (s - 1) < LIMIT
    k1, k2 = (math.floor(m * 2 ** (s + 1) + 0.5) for m in (0.01 / 0.017, 0.003 / 0.017))
    assert k1 * 128 + k2 * 255 + 2**s >= LIMIT  # the shift is the largest that fits
    pool = proofs["pool"]
    sp = pool.shift
    assert pool.kappa.tolist() == [math.floor(0.017 / (9 * 0.0071) * 2**sp + 0.5)] * 2
    assert pool.max_abs_acc.tolist() == [255 * 9] * 2


def test_bound_that_cannot_be_met_is_an_error_naming_the_layer():
    qnet = _qnet(OneConv(nn.Conv2d(1, 2, 3)), (1, 6, 6), {"input": 1 / 255, "conv": 1e-12})
    with pytest.raises(QuantizationError, match=r"layer 'conv': no shift meets the int32 bound"):
        derive_params(qnet)


def test_kappa_rounding_to_zero_on_a_channel_that_matters_is_an_error():
    conv = nn.Conv2d(1, 2, 3, bias=False)
    with torch.no_grad():
        conv.weight[0] = 1.0
        conv.weight[1] = 5.8e-5
    max_acc = 255 * 127 * 9
    m0 = 0.7 * LIMIT / max_acc  # only shift 0 fits channel 0; channel 1's multiplier ~0.3 < 0.5
    s_out = (1 / 255) * (1.0 / 127) / m0
    qnet = _qnet(OneConv(conv), (1, 6, 6), {"input": 1 / 255, "conv": s_out})
    with pytest.raises(QuantizationError, match=r"layer 'conv': channel 1: kappa rounds to 0 at the largest shift"):
        derive_params(qnet)


def test_all_zero_channel_gets_kappa_zero_without_limiting_the_shift():
    conv = nn.Conv2d(1, 2, 3, bias=False)
    with torch.no_grad():
        conv.weight[1] = 0.0
    qnet = _qnet(OneConv(conv), (1, 6, 6), {"input": 1 / 255, "conv": 0.01})
    p = derive_params(qnet)["conv"]
    assert p.kappa[1] == 0 and p.kappa[0] > 0 and p.bound[1] == abs(p.lambda_[1])


def test_precision_gate_names_the_channel_and_quant_json_shows_the_margins():
    """A channel whose multiplier rounds to kappa 1 (37.5 % error) fails the gate; quant.json
    carries every channel's bits and the margin over the gate."""
    from d2d_deploy.errors import QuantizationError
    from d2d_deploy.quant.int_params import MIN_MULTIPLIER_BITS, LayerProof, _check_precision

    def proof(kappa, mult, max_acc):
        return LayerProof(10, np.array(kappa, np.int64), None, np.zeros(len(kappa), np.int64), None,
                          np.array(max_acc, np.int64), np.zeros(len(kappa), np.int64), np.array(mult) / 1024)

    _check_precision("ok", proof([1000, 64], [1000.2, 64.3], [10_000, 10_000]))  # 1 part in 128: 7 bits
    _check_precision("tiny", proof([1000, 1], [1000.2, 1.6], [10_000, 100]))  # 1.6/1024 * 100 < 1 LSB: exempt
    with pytest.raises(QuantizationError, match=r"layer 'conv': channel 1: multiplier .* 1 / 2\^10 "
                                                r"\(relative error 37\.5 %, 1\.4 bits < the 5 required\)"):
        _check_precision("conv", proof([1000, 1], [1000.2, 1.6], [10_000, 10_000]))
    assert MIN_MULTIPLIER_BITS == 5


def test_quant_json_has_multiplier_margins():
    import testnets
    from d2d_deploy.quant.api import quantize_model

    factory, shape = testnets.TEST_NETWORKS["odd_plain"]
    result = quantize_model(factory(seed=0), "random", input_shape=shape, calib_frames=4, progress=False)
    for entry in result.report["layers"]:
        if "shift" not in entry:
            continue
        proof = result.proofs[entry["name"]]
        bits = -np.log2(np.abs(proof.kappas / 2.0**proof.shift - proof.multiplier) / np.abs(proof.multiplier))
        assert entry["multiplier_bits_min"] == pytest.approx(bits[proof.multiplier_matters].min())
        assert entry["multiplier_margin_bits"] == pytest.approx(entry["multiplier_bits_min"] - 5) and \
            entry["multiplier_margin_bits"] > 0
        assert len(entry["multiplier_bits_per_channel"]) == len(proof.kappas)
