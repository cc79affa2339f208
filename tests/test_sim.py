"""The numpy integer simulator against references written differently: closed forms, plain
Python loops over tiny graphs, and torch float64 convolutions on integers (exact here: every
value stays far below 2^53). Also the int32 overflow check and the test-graph builder."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from d2d_deploy import sim
from d2d_deploy.errors import DataError, ModelError
from d2d_deploy.ir import DTYPE_RANGE, IntGraph, Layer, TensorInfo
from random_graphs import KINDS, fcnn_like_graph, random_graph, test_images


# ---------------------------------------------------------------------------------------------
# closed forms
def test_requantize_floors_negative_values_and_clamps():
    acc = np.array([-3, -1, 0, 1, 3, 1000, -1000])
    y = sim.requantize(acc, 1, 0, 1, -128, 127)
    # floor(-1.5) = -2, floor(-0.5) = -1, floor(0.5) = 0, floor(1.5) = 1; then the clamp
    assert y.tolist() == [-2, -1, 0, 0, 1, 127, -128]
    # rounding half up by the term 1 << (s - 1) in lambda: 3*5 = 15 -> 15/4 = 3.75 -> 4
    assert sim.requantize(np.array([5]), 3, 2, 2, 0, 255).tolist() == [4]
    # ReLU: negative t clamps to 0
    assert sim.requantize(np.array([-7]), 5, 0, 3, 0, 255).tolist() == [0]


def test_requantize_is_per_channel_on_the_last_axis():
    acc = np.ones((2, 3, 4, 2), dtype=np.int64) * 10
    y = sim.requantize(acc, np.array([1, 3]), np.array([0, 2]), 1, 0, 255)
    assert np.all(y[..., 0] == 5) and np.all(y[..., 1] == 16)  # (30 + 2) >> 1


def test_int32_limits_exactly():
    sim.requantize(np.array([2**31 - 1, -(2**31 - 1)]), 1, 0, 0, -128, 127)  # fits
    with pytest.raises(sim.Int32OverflowError, match="2147483648"):
        sim.requantize(np.array([2**30]), 2, 0, 0, 0, 255, layer="x")
    with pytest.raises(sim.Int32OverflowError, match="layer 'l3'.*kappa\\*acc \\+ lambda"):
        sim.requantize(np.array([2**30]), 1, 2**30, 0, 0, 255, layer="l3")
    assert issubclass(sim.Int32OverflowError, ModelError) and sim.Int32OverflowError.exit_code == 2


# ---------------------------------------------------------------------------------------------
# plain-loop references on tiny hand-built graphs
def naive_conv(x, w, stride, pad, depthwise=False):
    """x [H][W][Cin] python ints; explicit bounds instead of a padded copy."""
    h, w_in, cin = x.shape
    kh, kw = w.shape[1:3]
    sh, sw = stride
    pt, pl, pb, pr = pad
    ho, wo = (h + pt + pb - kh) // sh + 1, (w_in + pl + pr - kw) // sw + 1
    cout = w.shape[0]
    out = np.zeros((ho, wo, cout), dtype=object)
    for oh in range(ho):
        for ow in range(wo):
            for co in range(cout):
                total = 0
                for i in range(kh):
                    for j in range(kw):
                        ih, iw = oh * sh + i - pt, ow * sw + j - pl
                        if 0 <= ih < h and 0 <= iw < w_in:
                            if depthwise:
                                total += int(x[ih, iw, co]) * int(w[co, i, j])
                            else:
                                total += sum(int(x[ih, iw, ci]) * int(w[co, i, j, ci]) for ci in range(cin))
                out[oh, ow, co] = total
    return out


def naive_requant(acc, kappa, lam, shift, lo, hi):
    out = np.zeros(acc.shape, dtype=object)
    for idx in np.ndindex(acc.shape):
        t = int(kappa[idx[-1]]) * int(acc[idx]) + int(lam[idx[-1]])
        out[idx] = min(max(t // (2**shift), lo), hi)  # Python // is the floor
    return out


def tiny_graph(layer_specs, input_shape, seed=0):
    """IntGraph from (op, kwargs) in a chain; parameters random and small (no overflow)."""
    rng = np.random.default_rng(seed)
    tensors = {"x": TensorInfo("x", input_shape, "uint8", 1 / 255)}
    layers, src = [], "x"
    for i, (op, spec) in enumerate(layer_specs):
        name = f"l{i}"
        h, w, c = tensors[src].shape
        kernel, stride, pad = spec.get("kernel", (1, 1)), spec.get("stride", (1, 1)), spec.get("pad", (0, 0, 0, 0))
        ho, wo = (h + pad[0] + pad[2] - kernel[0]) // stride[0] + 1, (w + pad[1] + pad[3] - kernel[1]) // stride[1] + 1
        cout = spec.get("cout", c)
        dtype = spec.get("dtype", "uint8")
        lo, hi = DTYPE_RANGE[dtype]
        attrs = {"kernel": kernel, "stride": stride, "pad": pad}
        shift = 9
        kappa = rng.integers(-40, 120, cout).astype(np.int32)
        lam = rng.integers(-3000, 3000, cout).astype(np.int32)
        layer = Layer(name, op, [src], name, attrs=attrs, kappa=kappa, lambda_=lam, shift=shift, out_lo=lo, out_hi=hi)
        if op == "conv":
            layer.weight = rng.integers(-127, 128, (cout, *kernel, c)).astype(np.int8)
        elif op == "dwconv":
            layer.weight = rng.integers(-127, 128, (c, *kernel)).astype(np.int8)
        elif op == "linear":
            layer.attrs = {}
            layer.weight = rng.integers(-127, 128, (cout, h * w * c)).astype(np.int8)
            ho, wo = 1, 1
        elif op == "maxpool":
            layer.kappa = layer.lambda_ = None
            dtype = tensors[src].dtype
            layer.out_lo, layer.out_hi = DTYPE_RANGE[dtype]
        tensors[name] = TensorInfo(name, (ho, wo, cout), dtype, 0.01)
        layers.append(layer)
        src = name
    return IntGraph("tiny", "x", [src], tensors, layers)


def test_conv_and_dwconv_match_plain_loops():
    g = tiny_graph([("conv", {"kernel": (3, 3), "stride": (2, 2), "pad": (1, 0, 1, 1), "cout": 3, "dtype": "int8"}),
                    ("dwconv", {"kernel": (3, 2), "stride": (1, 2), "pad": (1, 1, 0, 1)}),
                    ("conv", {"kernel": (2, 3), "stride": (1, 1), "pad": (0, 2, 1, 0), "cout": 2})], (7, 9, 2), seed=3)
    x = np.random.default_rng(1).integers(0, 256, (2, 7, 9, 2)).astype(np.uint8)
    out = sim.simulate(g, x)
    for n in range(2):
        value = x[n].astype(object)
        for layer in g.layers:
            acc = naive_conv(value, layer.weight, layer.stride, layer.pad, depthwise=layer.op == "dwconv")
            value = naive_requant(acc, layer.kappa, layer.lambda_, layer.shift, layer.out_lo, layer.out_hi)
            assert np.array_equal(out[layer.output][n], value.astype(np.int64)), layer.name
    assert out["l0"].min() < 0  # the int8 path was exercised


def test_pools_match_plain_loops_including_padding():
    g = tiny_graph([("conv", {"kernel": (1, 1), "cout": 2, "dtype": "int8"}),
                    ("maxpool", {"kernel": (3, 3), "stride": (2, 2), "pad": (1, 1, 1, 1)}),
                    ("avgpool", {"kernel": (2, 3), "stride": (1, 1), "pad": (1, 1, 0, 1), "dtype": "int8"})], (6, 7, 1), seed=5)
    x = np.random.default_rng(2).integers(0, 256, (1, 6, 7, 1)).astype(np.uint8)
    out = sim.simulate(g, x)
    conv = out["l0"][0]
    assert conv.min() < 0
    ho, wo, c = g.tensors["l1"].shape
    for oh in range(ho):
        for ow in range(wo):
            for ch in range(c):
                inside = [conv[oh * 2 + i - 1, ow * 2 + j - 1, ch] for i in range(3) for j in range(3)
                          if 0 <= oh * 2 + i - 1 < conv.shape[0] and 0 <= ow * 2 + j - 1 < conv.shape[1]]
                assert out["l1"][0, oh, ow, ch] == max(inside)  # padding never wins, even over negatives
    ap = g.layers[2]
    pooled = out["l1"][0]
    acc = np.zeros(g.tensors["l2"].shape, dtype=object)
    for oh in range(acc.shape[0]):
        for ow in range(acc.shape[1]):
            for ch in range(acc.shape[2]):
                acc[oh, ow, ch] = sum(int(pooled[oh + i - 1, ow + j - 1, ch]) for i in range(2) for j in range(3)
                                      if 0 <= oh + i - 1 < pooled.shape[0] and 0 <= ow + j - 1 < pooled.shape[1])
    assert np.array_equal(out["l2"][0], naive_requant(acc, ap.kappa, ap.lambda_, ap.shift, ap.out_lo, ap.out_hi).astype(np.int64))


def test_maxpool_padding_is_the_dtype_minimum_for_int8():
    layer = Layer("mp", "maxpool", ["x"], "y", attrs={"kernel": (2, 2), "stride": (1, 1), "pad": (1, 1, 0, 0)}, out_lo=-128, out_hi=127)
    g = IntGraph("g", "x", ["y"], {"x": TensorInfo("x", (2, 2, 1), "int8", 1.0), "y": TensorInfo("y", (2, 2, 1), "int8", 1.0)}, [layer])
    x = np.full((1, 2, 2, 1), -100, dtype=np.int64)
    assert np.all(sim.run_layer(layer, [x], g) == -100)  # zero padding would give 0


def test_linear_flattens_in_hwc_order():
    g = tiny_graph([("linear", {"cout": 3, "dtype": "int8"})], (2, 3, 2), seed=7)
    layer = g.layers[0]
    x = np.random.default_rng(4).integers(0, 256, (3, 2, 3, 2)).astype(np.uint8)
    out = sim.simulate(g, x)
    for n in range(3):
        acc = np.zeros((1, 1, 3), dtype=object)
        for co in range(3):
            acc[0, 0, co] = sum(int(x[n, h, w, c]) * int(layer.weight[co, h * 3 * 2 + w * 2 + c])
                                for h in range(2) for w in range(3) for c in range(2))
        want = naive_requant(acc, layer.kappa, layer.lambda_, layer.shift, layer.out_lo, layer.out_hi)
        assert np.array_equal(out["l0"][n], want.astype(np.int64))


def test_add_matches_closed_form_and_checks_partial_sums():
    layer = Layer("add", "add", ["a", "b"], "y", kappa=np.array([3], np.int32), kappa2=np.array([-2], np.int32),
                  lambda_=np.array([4], np.int32), shift=2, out_lo=-128, out_hi=127)
    a = np.array([[[[10, -7]]]]), np.array([[[[-20, 5]]]])
    y = sim.add_requant(a[0], a[1], layer)
    # (3*10 - 2*-20 + 4) >> 2 = 74 >> 2 = 18; (3*-7 - 2*5 + 4) = -27 -> floor(-6.75) = -7
    assert y.ravel().tolist() == [18, -7]
    big = Layer("add", "add", ["a", "b"], "y", kappa=np.array([2**24], np.int32), kappa2=np.array([2**24], np.int32),
                lambda_=np.array([0], np.int32), shift=0, out_lo=0, out_hi=255)
    with pytest.raises(sim.Int32OverflowError, match="layer 'add'"):
        sim.add_requant(np.array([100]), np.array([100]), big)  # each product fits, the sum does not


def naive_decode(x, lut, d_max_mm, cell_px):
    h, w, _ = x.shape
    p = [[int(lut[0][int(x[i, j, 0]) + 128]) for j in range(w)] for i in range(h)]
    d = [[int(lut[1][int(x[i, j, 1]) + 128]) for j in range(w)] for i in range(h)]
    led = [[int(lut[2][int(x[i, j, 2]) + 128]) for j in range(w)] for i in range(h)]
    if sum(map(sum, p)) == 0:  # no position weight: every cell weighs 1
        p = [[1] * w for _ in range(h)]
    s = sum(map(sum, p))
    # coordinate in pixels * 256: 256 * (cell_px * k + (cell_px - 1) / 2) = 128 * (2 * cell_px * k + cell_px - 1)
    u = sum(p[i][j] * 128 * (2 * cell_px * j + cell_px - 1) for i in range(h) for j in range(w)) // s
    v = sum(p[i][j] * 128 * (2 * cell_px * i + cell_px - 1) for i in range(h) for j in range(w)) // s
    dd = sum(p[i][j] * d[i][j] for i in range(h) for j in range(w)) * d_max_mm // (255 * s)
    ll = sum(p[i][j] * led[i][j] for i in range(h) for j in range(w)) // s
    return [u, v, dd, ll]


@pytest.mark.parametrize("cell_px", [8, 4])
def test_decode_matches_plain_loops(cell_px):
    rng = np.random.default_rng(cell_px)
    lut = rng.integers(0, 256, (3, 256)).astype(np.uint8)
    x = rng.integers(-128, 128, (3, 5, 6, 3))
    out = sim.decode(x, lut, 4321, cell_px)
    for n in range(3):
        assert out[n].tolist() == naive_decode(x[n], lut, 4321, cell_px)


def test_decode_single_hot_cell_and_empty_map():
    lut = np.zeros((3, 256), np.uint8)
    lut[0, 255] = 200  # only q = 127 has position weight
    lut[1, :] = 128  # depth 128/255 of d_max everywhere
    lut[2, 255] = 255
    x = np.full((2, 20, 20, 3), -128)
    x[0, 5, 10, :] = 127  # row 5, column 10
    out = sim.decode(x, lut, 5000, 8)
    assert out[0].tolist() == [(8 * 10 + 3.5) * 256, (8 * 5 + 3.5) * 256, 128 * 5000 // 255, 255]
    # S == 0: uniform weights -> the map centre (79.5 px), the mean depth, the mean LED (0 here)
    assert out[1].tolist() == [int(79.5 * 256), int(79.5 * 256), 128 * 5000 // 255, 0]


# ---------------------------------------------------------------------------------------------
# torch float64 reference, layer by layer, on every test-graph kind
def torch_layer(layer, graph, inputs):
    """One layer from its (simulated) inputs, via torch float64 (exact on these integers)."""
    x = torch.tensor(inputs[0], dtype=torch.float64).permute(0, 3, 1, 2)  # NCHW
    if layer.op == "add":
        t = int(layer.kappa[0]) * inputs[0] + int(layer.kappa2[0]) * inputs[1] + int(layer.lambda_[0])
        return np.clip(np.floor_divide(t, 2**layer.shift), layer.out_lo, layer.out_hi)
    if layer.op == "decode":
        return np.array([naive_decode(f, layer.lut, layer.attrs["d_max_mm"], layer.attrs["cell_px"]) for f in inputs[0]])
    if layer.op == "linear":
        acc = torch.tensor(inputs[0].reshape(len(inputs[0]), -1), dtype=torch.float64) @ torch.tensor(layer.weight.T, dtype=torch.float64)
        acc = acc[:, None, None, :]
    else:
        pt, pl, pb, pr = layer.pad
        if layer.op == "maxpool":
            xp = F.pad(x, (pl, pr, pt, pb), value=-1e9)
            return F.max_pool2d(xp, layer.kernel, layer.stride).permute(0, 2, 3, 1).numpy().astype(np.int64)
        xp = F.pad(x, (pl, pr, pt, pb))
        c = x.shape[1]
        if layer.op == "conv":
            w, groups = torch.tensor(layer.weight, dtype=torch.float64).permute(0, 3, 1, 2), 1
        elif layer.op == "dwconv":
            w, groups = torch.tensor(layer.weight, dtype=torch.float64)[:, None], c
        else:  # avgpool: window sum
            w, groups = torch.ones((c, 1, *layer.kernel), dtype=torch.float64), c
        acc = F.conv2d(xp, w, stride=layer.stride, groups=groups).permute(0, 2, 3, 1)
    t = acc.numpy().astype(np.int64) * layer.kappa.astype(np.int64) + layer.lambda_.astype(np.int64)
    return np.clip(np.floor_divide(t, 2**layer.shift), layer.out_lo, layer.out_hi)


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_matches_torch_float64_layer_by_layer(kind):
    graph = random_graph(kind, seed=1)
    for label, images in test_images(graph.tensor(graph.input).shape, n_random=2, seed=9).items():
        out = sim.simulate(graph, images)
        for layer in graph.layers:
            want = torch_layer(layer, graph, [out[t] for t in layer.inputs])
            assert np.array_equal(out[layer.output], want), f"{kind}/{label}: layer {layer.name}"


# ---------------------------------------------------------------------------------------------
# the overflow check, interfaces, speed
def test_overflow_is_caught_when_kappa_is_too_large():
    graph = random_graph("conv3x3_s1", seed=0)
    layer = graph.layer("conv2")
    layer.kappa = (layer.kappa.astype(np.int64) * 4096).clip(-(2**31), 2**31 - 1).astype(np.int32)
    with pytest.raises(sim.Int32OverflowError) as info:
        sim.simulate(graph, np.full((1, 37, 53, 3), 255, np.uint8))
    assert info.value.layer == "conv2" and info.value.max_abs >= 2**31
    assert "conv2" in str(info.value)


def test_builder_graphs_meet_the_int32_bound_and_are_not_degenerate():
    """The bound recomputed here from the arrays; outputs must vary (tests need teeth)."""
    for kind in KINDS:
        graph = random_graph(kind, seed=2)
        out = sim.simulate(graph, np.random.default_rng(0).integers(0, 256, (2, *graph.tensor(graph.input).shape)))
        for layer in graph.layers:
            in_max = 255 if graph.tensor(layer.inputs[0]).dtype == "uint8" else 128
            if layer.op in ("conv", "dwconv", "linear"):
                sum_w = np.abs(layer.weight.astype(np.int64)).reshape(layer.weight.shape[0], -1).sum(axis=1)
                bound = np.abs(layer.kappa.astype(np.int64)) * in_max * sum_w + np.abs(layer.lambda_.astype(np.int64))
                assert bound.max() < 2**31, (kind, layer.name)
            if layer.op != "decode":
                assert len(np.unique(out[layer.output])) > 3, (kind, layer.name)


def test_single_frame_and_bad_shapes():
    graph = random_graph("pointwise", 0)
    frame = np.random.default_rng(0).integers(0, 256, (37, 53, 3)).astype(np.uint8)
    out = sim.simulate(graph, frame)
    assert out["input"].shape == (1, 37, 53, 3) and out["input"].dtype == np.int64
    assert np.array_equal(out["pw2"][0], sim.simulate(graph, frame[None])["pw2"][0])
    with pytest.raises(DataError, match="expects"):
        sim.simulate(graph, np.zeros((1, 37, 52, 3), np.uint8))
    with pytest.raises(DataError, match="0..255"):
        sim.simulate(graph, np.full((1, 37, 53, 3), 256))


def test_fcnn_like_graph_64_frames_shapes():
    """A 64-frame batch runs through every layer (its speed is bench/bench_sim.py's figure)."""
    graph = fcnn_like_graph(seed=0)
    assert [l.name for l in graph.layers] == ["conv1", "conv2", "conv3", "conv4", "conv5", "head", "decode"]
    images = np.random.default_rng(0).integers(0, 256, (64, 160, 160, 1)).astype(np.uint8)
    out = sim.simulate(graph, images)
    assert out["conv1"].shape == (64, 160, 160, 8) and out["head"].shape == (64, 20, 20, 3)
    assert out["decode"].shape == (64, 4)
