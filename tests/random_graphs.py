"""Random-but-valid IntGraphs for tests (this helper's and every other stage's).

`random_graph(kind, seed)` builds a small graph exercising one feature (KINDS lists them:
odd sizes such as 37x53, strides, kernels 1/3/5/7, depthwise, pools incl. global, residual
add, linear head, int8 intermediates, the decode head, padded convs with C_in % 4 == 0); `fcnn_like_graph(seed)` is shaped
like the FCNN (the six layers of d2d_drone/models/fcnn.py) plus the integer decode.

Weights are random int8 in [-127, 127]. Each layer's kappa/lambda/shift map the layer's
accumulator, as seen on a few random calibration frames, onto its output range (so outputs
are spread, partly clamped, never constant), with the largest shift for which the int32
bound |kappa| * max|acc| + |lambda| < 2^31 still holds (kappa, lambda and the bound by the
quantizer's own d2d_deploy/quant/requant.py, round half up) (max|acc| = 255 * sum|w| for uint8
inputs, 128 * sum|w| for int8): graphs sit close to the bound, as the quantizer's do.
A few channels get a negative kappa (legal in the IR). Deterministic for a given seed.

Also: `assert_graphs_equal(a, b)` (field by field, arrays exact) and `test_images(...)`
(random plus the adversarial all-0, all-255 and checkerboard frames).
"""
from __future__ import annotations

import numpy as np

from d2d_deploy import sim
from d2d_deploy.ir import DTYPE_RANGE, IntGraph, Layer, TensorInfo, conv_out_size
from d2d_deploy.quant.requant import INT32_LIMIT, MAX_SHIFT, accumulator_bound, fixed_point, requant_params, rounding_term

KINDS = (
    "conv3x3_s1", "conv3x3_s2", "conv5x5", "conv7x7", "pointwise", "dwconv", "maxpool",
    "avgpool", "global_avgpool", "add", "linear", "int8_act", "decode", "padded_c8",
)
INPUT_HW = (37, 53)  # odd on purpose: stride-2 edges, tiles that do not divide
CALIB_FRAMES = 4
NEGATIVE_KAPPA_FRACTION = 0.15


def find_shift(mult: np.ndarray, offset: np.ndarray, max_abs_acc: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Integer (kappa, lambda, shift) for the real map y = mult * acc + offset, per channel.

    The largest shift <= MAX_SHIFT whose kappa/lambda (rounding term included) meet the int32
    bound |kappa| * max_abs_acc + |lambda| < 2^31 on every channel.
    """
    for shift in range(MAX_SHIFT, -1, -1):
        kappa, lambda_ = requant_params(mult, offset, shift)
        kappa[kappa == 0] = np.where(mult[kappa == 0] < 0, -1, 1)
        if np.all(accumulator_bound(kappa, max_abs_acc, lambda_) < INT32_LIMIT):
            return kappa.astype(np.int32), lambda_.astype(np.int32), shift
    raise ValueError("no shift meets the int32 bound")


class GraphBuilder:
    """Appends layers one by one; keeps calibration activations to choose each layer's requant."""

    def __init__(self, name: str, input_shape: tuple[int, int, int], seed: int, input_name: str = "input"):
        self.rng = np.random.default_rng(seed)
        self.name = name
        self.input = input_name
        self.tensors = {input_name: TensorInfo(input_name, tuple(input_shape), "uint8", 1.0 / 255.0)}
        self.layers: list[Layer] = []
        calib = self.rng.integers(0, 256, (CALIB_FRAMES, *input_shape))
        self.values = {input_name: calib.astype(np.int64)}

    # -- parameter choices ------------------------------------------------------------------
    def weights(self, shape) -> np.ndarray:
        return self.rng.integers(-127, 128, shape).astype(np.int8)

    def kappa_signs(self, channels: int) -> np.ndarray:
        return np.where(self.rng.random(channels) < NEGATIVE_KAPPA_FRACTION, -1.0, 1.0)

    def calibrated_map(self, acc: np.ndarray, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
        """Real (mult, offset) spreading the calibration accumulators over [lo, hi] per channel."""
        flat = acc.reshape(-1, acc.shape[-1]).astype(np.float64)
        mean, std = flat.mean(axis=0), np.maximum(flat.std(axis=0), 1.0)
        if lo >= 0:  # ReLU-like: about a quarter clamps at lo, the top rarely saturates
            centre, mult = lo + 0.3 * (hi - lo), 0.45 * (hi - lo) / (2.0 * std)
        else:
            centre, mult = 0.5 * (lo + hi), 0.45 * (hi - lo) / (2.5 * std)
        mult = mult * self.kappa_signs(acc.shape[-1])
        return mult, centre - mult * mean

    def in_abs_max(self, tensor: str) -> int:
        lo, hi = DTYPE_RANGE[self.tensors[tensor].dtype]
        return max(abs(lo), abs(hi))

    # -- layers -----------------------------------------------------------------------------
    def _append(self, layer: Layer, shape: tuple[int, ...], dtype: str) -> str:
        self.tensors[layer.output] = TensorInfo(layer.output, tuple(shape), dtype, float(self.rng.uniform(0.004, 0.06)))
        self.layers.append(layer)
        inputs = [self.values[t] for t in layer.inputs]
        graph = IntGraph(self.name, self.input, [layer.output], self.tensors, self.layers)
        self.values[layer.output] = sim.run_layer(layer, inputs, graph)
        return layer.output

    def _requant_layer(self, name, op, src, out_shape, dtype, relu, hi, attrs, weight, acc, sum_abs_w):
        lo_t, hi_t = DTYPE_RANGE[dtype]
        lo = 0 if relu else lo_t
        hi = hi_t if hi is None else hi
        mult, offset = self.calibrated_map(acc, lo, hi)
        kappa, lambda_, shift = find_shift(mult, offset, self.in_abs_max(src) * sum_abs_w)
        layer = Layer(name, op, [src], name, attrs=attrs, weight=weight, kappa=kappa, lambda_=lambda_,
                      shift=shift, out_lo=lo, out_hi=hi)
        return self._append(layer, out_shape, dtype)

    def _geometry(self, src, kernel, stride, pad):
        h, w, _ = self.tensors[src].shape
        pad = tuple(pad) if pad is not None else (kernel[0] // 2, kernel[1] // 2, kernel[0] // 2, kernel[1] // 2)
        attrs = {"kernel": tuple(kernel), "stride": tuple(stride), "pad": pad}
        out_hw = (conv_out_size(h, kernel[0], stride[0], pad[0], pad[2]), conv_out_size(w, kernel[1], stride[1], pad[1], pad[3]))
        return attrs, out_hw

    def conv(self, name, src, cout, kernel=(3, 3), stride=(1, 1), pad=None, dtype="uint8", relu=True, hi=None) -> str:
        attrs, (ho, wo) = self._geometry(src, kernel, stride, pad)
        cin = self.tensors[src].shape[2]
        weight = self.weights((cout, kernel[0], kernel[1], cin))
        acc = sim.conv_acc(self.values[src], weight, attrs["kernel"], attrs["stride"], attrs["pad"])
        sum_abs_w = np.abs(weight.astype(np.int64)).reshape(cout, -1).sum(axis=1)
        return self._requant_layer(name, "conv", src, (ho, wo, cout), dtype, relu, hi, attrs, weight, acc, sum_abs_w)

    def dwconv(self, name, src, kernel=(3, 3), stride=(1, 1), pad=None, dtype="uint8", relu=True, hi=None) -> str:
        attrs, (ho, wo) = self._geometry(src, kernel, stride, pad)
        c = self.tensors[src].shape[2]
        weight = self.weights((c, kernel[0], kernel[1]))
        acc = sim.dwconv_acc(self.values[src], weight, attrs["kernel"], attrs["stride"], attrs["pad"])
        sum_abs_w = np.abs(weight.astype(np.int64)).reshape(c, -1).sum(axis=1)
        return self._requant_layer(name, "dwconv", src, (ho, wo, c), dtype, relu, hi, attrs, weight, acc, sum_abs_w)

    def linear(self, name, src, cout, dtype="uint8", relu=True) -> str:
        k = int(np.prod(self.tensors[src].shape))
        weight = self.weights((cout, k))
        acc = sim.linear_acc(self.values[src], weight)
        sum_abs_w = np.abs(weight.astype(np.int64)).sum(axis=1)
        return self._requant_layer(name, "linear", src, (1, 1, cout), dtype, relu, None, {}, weight, acc, sum_abs_w)

    def avgpool(self, name, src, kernel, stride, pad=(0, 0, 0, 0), dtype=None) -> str:
        """Keeps the input scale (mult ~ 1/window, jittered per channel); output dtype = input's."""
        attrs, (ho, wo) = self._geometry(src, kernel, stride, pad)
        c = self.tensors[src].shape[2]
        dtype = dtype or self.tensors[src].dtype
        lo, hi = DTYPE_RANGE[dtype]
        window = kernel[0] * kernel[1]
        mult = self.rng.uniform(0.9, 1.1, c) / window
        kappa, lambda_, shift = find_shift(mult, np.zeros(c), np.full(c, self.in_abs_max(src) * window))
        layer = Layer(name, "avgpool", [src], name, attrs=attrs, kappa=kappa, lambda_=lambda_, shift=shift, out_lo=lo, out_hi=hi)
        return self._append(layer, (ho, wo, c), dtype)

    def global_avgpool(self, name, src) -> str:
        h, w, _ = self.tensors[src].shape
        return self.avgpool(name, src, (h, w), (1, 1))

    def maxpool(self, name, src, kernel, stride, pad=(0, 0, 0, 0)) -> str:
        attrs, (ho, wo) = self._geometry(src, kernel, stride, pad)
        src_info = self.tensors[src]
        lo, hi = DTYPE_RANGE[src_info.dtype]
        layer = Layer(name, "maxpool", [src], name, attrs=attrs, out_lo=lo, out_hi=hi)
        return self._append(layer, (ho, wo, src_info.shape[2]), src_info.dtype)

    def add(self, name, src0, src1, dtype="uint8", relu=True) -> str:
        lo_t, hi = DTYPE_RANGE[dtype]
        lo = 0 if relu else lo_t
        m0, m1 = self.rng.uniform(0.4, 0.9, 2)
        bound0, bound1 = self.in_abs_max(src0), self.in_abs_max(src1)
        offset = 0.1 * (hi - lo) * self.rng.uniform(-1, 1)
        # one shift for both terms: the largest whose kappa, kappa2 and lambda keep the int32 bound
        for shift in range(MAX_SHIFT, -1, -1):
            k0, k1 = (int(fixed_point(m, shift)) for m in (m0, m1))
            lam = int(fixed_point(offset, shift)) + rounding_term(shift)
            if accumulator_bound(k0, bound0, lam, k1, bound1) < INT32_LIMIT:
                break
        layer = Layer(name, "add", [src0, src1], name, kappa=np.array([k0], np.int32), kappa2=np.array([k1], np.int32),
                      lambda_=np.array([lam], np.int32), shift=shift, out_lo=lo, out_hi=hi)
        return self._append(layer, self.tensors[src0].shape, dtype)

    def decode(self, name, src, d_max_mm=5000, cell_px=8) -> str:
        q = np.arange(-128, 128, dtype=np.float64)
        scales = self.rng.uniform(1 / 24, 1 / 10, 3)  # logit per LSB of each map
        lut = np.stack([np.round(255.0 / (1.0 + np.exp(-q * s))) for s in scales]).astype(np.uint8)
        layer = Layer(name, "decode", [src], name, attrs={"d_max_mm": int(d_max_mm), "cell_px": int(cell_px)}, lut=lut)
        self.tensors[name] = TensorInfo(name, (4,), "int32", 1.0)
        self.layers.append(layer)
        self.values[name] = sim.decode(self.values[src], lut, d_max_mm, cell_px)
        return name

    def build(self, outputs: list[str], meta: dict) -> IntGraph:
        return IntGraph(self.name, self.input, list(outputs), dict(self.tensors), list(self.layers), meta=dict(meta))


def random_graph(kind: str, seed: int = 0) -> IntGraph:
    """A small valid graph exercising `kind` (one of KINDS), deterministic in `seed`."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind '{kind}'; one of {', '.join(KINDS)}")
    h, w = INPUT_HW
    channels = {"conv7x7": 1, "conv5x5": 2, "decode": 4}.get(kind, 3)
    if kind == "decode":
        h, w = 20, 20
    b = GraphBuilder(f"test_{kind}", (h, w, channels), seed)
    x = b.input
    if kind == "conv3x3_s1":
        x = b.conv("conv1", x, 5)
        x = b.conv("conv2", x, 7, pad=(1, 1, 1, 1))
    elif kind == "conv3x3_s2":
        x = b.conv("conv1", x, 5, stride=(2, 2))  # 37x53 -> 19x27
        x = b.conv("conv2", x, 6, stride=(2, 2), pad=(0, 0, 1, 1))  # asymmetric ("same") padding
        x = b.conv("conv3", x, 3, stride=(2, 1), pad=(1, 0, 1, 0))
    elif kind == "conv5x5":
        x = b.conv("conv1", x, 6, kernel=(5, 5))
        x = b.conv("conv2", x, 5, kernel=(5, 5), stride=(2, 2))
        x = b.conv("conv3", x, 4, kernel=(3, 5), pad=(1, 2, 1, 2))
    elif kind == "conv7x7":
        x = b.conv("conv1", x, 5, kernel=(7, 7), stride=(2, 2))
        x = b.conv("conv2", x, 3, kernel=(7, 7), pad=(0, 0, 0, 0))
    elif kind == "pointwise":
        x = b.conv("pw1", x, 6, kernel=(1, 1), hi=150)  # ReLU6-like upper clamp
        x = b.conv("pw2", x, 5, kernel=(1, 1), stride=(2, 2))
    elif kind == "dwconv":
        x = b.conv("expand", x, 6, kernel=(1, 1))
        x = b.dwconv("dw1", x)
        x = b.dwconv("dw2", x, stride=(2, 2), hi=191)
        x = b.dwconv("dw3", x, kernel=(5, 5))
        x = b.conv("project", x, 5, kernel=(1, 1))
    elif kind == "maxpool":
        x = b.conv("conv1", x, 5)
        x = b.maxpool("pool1", x, (2, 2), (2, 2))  # 37x53 -> 18x26 (floor)
        x = b.maxpool("pool2", x, (3, 3), (2, 2), pad=(1, 1, 1, 1))
        x = b.conv("conv2", x, 3)
    elif kind == "avgpool":
        x = b.conv("conv1", x, 5)
        x = b.avgpool("pool1", x, (2, 2), (2, 2))
        x = b.avgpool("pool2", x, (3, 3), (1, 1), pad=(1, 1, 1, 1))  # padding counted
        x = b.conv("conv2", x, 3)
    elif kind == "global_avgpool":
        x = b.conv("conv1", x, 7, stride=(2, 2))
        x = b.global_avgpool("gap", x)
        x = b.linear("fc", x, 5)
    elif kind == "add":
        a = b.conv("conv1", x, 5)
        r = b.conv("conv2", a, 5)
        x = b.add("add1", a, r)
        r2 = b.conv("conv3", x, 5, kernel=(1, 1), dtype="int8", relu=False)
        x = b.add("add2", x, r2, dtype="int8", relu=False)
        x = b.conv("conv4", x, 4, stride=(2, 2))
    elif kind == "linear":
        x = b.conv("conv1", x, 5, stride=(2, 2))
        x = b.conv("conv2", x, 4, stride=(2, 2))
        x = b.linear("fc1", x, 10)
        x = b.linear("fc2", x, 4, dtype="int8", relu=False)
    elif kind == "int8_act":
        x = b.conv("conv1", x, 5, dtype="int8", relu=False)
        x = b.maxpool("pool1", x, (3, 3), (2, 2), pad=(1, 1, 1, 1))
        x = b.dwconv("dw1", x, dtype="int8", relu=False)
        x = b.avgpool("pool2", x, (2, 2), (2, 2))
        y = b.conv("conv2", x, 5, kernel=(1, 1), dtype="int8", relu=False)
        x = b.add("add1", x, y, dtype="int8", relu=False)
        x = b.conv("conv3", x, 4, dtype="uint8")
        x = b.linear("fc", x, 6, dtype="int8", relu=False)
    elif kind == "padded_c8":  # 3x3 s1 pad 1, C_in 8: the layers that land their input padded
        x = b.conv("conv1", x, 8)
        x = b.conv("conv2", x, 8, dtype="int8", relu=False)  # uint8 in
        x = b.conv("conv3", x, 7)                            # int8 in, a last group of 3 channels
    elif kind == "decode":
        x = b.conv("conv1", x, 6, kernel=(1, 1))
        x = b.conv("head", x, 3, kernel=(1, 1), dtype="int8", relu=False)
        x = b.decode("decode", x)
    meta = {"input_scale": 1.0 / 255.0, "source": "d2d_deploy.testing", "kind": kind, "seed": seed,
            "input_hwc": tuple(b.tensors[b.input].shape)}
    if kind == "decode":
        meta["decode"] = {"d_max_mm": 5000, "cell_px": 8, "outputs": ["u_q8", "v_q8", "d_mm", "led_u8"]}
    return b.build([x], meta)


def fcnn_like_graph(seed: int = 0, input_size: int = 160, width: float = 1.0) -> IntGraph:
    """The FCNN's six layers (d2d_drone/models/fcnn.py) with random int8 weights, plus decode."""
    c1, c2, c3, c4, c5 = (max(1, round(c * width)) for c in (8, 8, 16, 32, 32))
    b = GraphBuilder("fcnn", (input_size, input_size, 1), seed)
    x = b.conv("conv1", b.input, c1)
    x = b.conv("conv2", x, c2, stride=(2, 2))
    x = b.conv("conv3", x, c3, stride=(2, 2))
    x = b.conv("conv4", x, c4, stride=(2, 2))
    x = b.conv("conv5", x, c5, kernel=(1, 1))
    x = b.conv("head", x, 3, kernel=(1, 1), dtype="int8", relu=False)
    cell_px = input_size // b.tensors[x].shape[0]
    out = b.decode("decode", x, d_max_mm=5000, cell_px=cell_px)
    meta = {"input_scale": 1.0 / 255.0, "source": "d2d_deploy.testing", "arch": "fcnn", "seed": seed,
            "decode": {"d_max_mm": 5000, "cell_px": cell_px, "outputs": ["u_q8", "v_q8", "d_mm", "led_u8"]}}
    return b.build([out], meta)


def test_images(shape: tuple[int, int, int], n_random: int = 2, seed: int = 0) -> dict[str, np.ndarray]:
    """Named uint8 batches [N, H, W, C]: random frames, and the adversarial all 0 / all 255 / checkerboard."""
    h, w, c = shape
    rng = np.random.default_rng(seed)
    checker = ((np.arange(h)[:, None, None] + np.arange(w)[None, :, None] + np.zeros(c, int)) % 2) * 255
    return {
        "random": rng.integers(0, 256, (n_random, h, w, c)).astype(np.uint8),
        "zeros": np.zeros((1, h, w, c), np.uint8),
        "full": np.full((1, h, w, c), 255, np.uint8),
        "checkerboard": checker[None].astype(np.uint8),
    }


test_images.__test__ = False  # a helper, not a pytest test


def _same(a, b) -> bool:
    """Equal values with equal container types (a tuple is not a list), numbers by value."""
    if isinstance(a, (list, tuple, dict)) or isinstance(b, (list, tuple, dict)):
        if type(a) is not type(b) or len(a) != len(b):
            return False
        if isinstance(a, dict):
            return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
        return all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return _array_equal(a, b) and np.asarray(a).dtype == np.asarray(b).dtype
    return a == b


def _array_equal(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and np.array_equal(a, b)


def assert_graphs_equal(a: IntGraph, b: IntGraph) -> None:
    """Raise AssertionError naming the first field in which two IntGraphs differ (arrays exactly)."""
    for field in ("name", "input", "outputs", "meta"):
        assert _same(getattr(a, field), getattr(b, field)), f"graph.{field}: {getattr(a, field)!r} != {getattr(b, field)!r}"
    assert list(a.tensors) == list(b.tensors), f"tensor names/order: {list(a.tensors)} != {list(b.tensors)}"
    for name, ta in a.tensors.items():
        tb = b.tensors[name]
        assert _same((ta.name, ta.shape, ta.dtype, ta.scale), (tb.name, tb.shape, tb.dtype, tb.scale)), f"tensor '{name}': {ta} != {tb}"
    assert [l.name for l in a.layers] == [l.name for l in b.layers], "layer names/order differ"
    for la, lb in zip(a.layers, b.layers):
        for field in ("op", "inputs", "output", "attrs", "shift", "out_lo", "out_hi"):
            va, vb = getattr(la, field), getattr(lb, field)
            assert _same(va, vb), f"layer '{la.name}'.{field}: {va!r} != {vb!r}"
        for field in ("weight", "kappa", "kappa2", "lambda_", "lut"):
            va, vb = getattr(la, field), getattr(lb, field)
            assert _array_equal(va, vb), f"layer '{la.name}'.{field} differs"
