"""Hand-built IntGraphs for the planner tests: only shapes and ops matter to the planner, so
weights are zeros of the right shape and requantization constants are placeholders."""
from __future__ import annotations

import numpy as np

from d2d_deploy.ir import IntGraph, Layer, TensorInfo, conv_out_size


class GraphBuilder:
    def __init__(self, name: str, input_shape: tuple[int, int, int]):
        self.name = name
        self.tensors = {"input": TensorInfo("input", tuple(input_shape), "uint8", 1 / 255)}
        self.layers: list[Layer] = []

    def _add(self, name, op, inputs, out_shape, attrs=None, weight=None, channels=None, dtype="uint8", **extra):
        self.tensors[name] = TensorInfo(name, tuple(out_shape), dtype, 0.01)
        layer = Layer(name, op, list(inputs), name, dict(attrs or {}), weight=weight, shift=8, **extra)
        if channels is not None:
            layer.kappa = np.ones(channels, np.int32)
            layer.lambda_ = np.zeros(channels, np.int32)
        self.layers.append(layer)
        return name

    def shape(self, name):
        return self.tensors[name].shape

    def conv(self, name, x, cout, k=3, s=1, p=None, dw=False, dtype="uint8"):
        h, w, cin = self.shape(x)
        kh, kw = (k, k) if isinstance(k, int) else k
        sh, sw = (s, s) if isinstance(s, int) else s
        pad = (kh // 2, kw // 2, kh // 2, kw // 2) if p is None else p
        out = (conv_out_size(h, kh, sh, pad[0], pad[2]), conv_out_size(w, kw, sw, pad[1], pad[3]), cin if dw else cout)
        weight = np.zeros((cin, kh, kw) if dw else (cout, kh, kw, cin), np.int8)
        return self._add(name, "dwconv" if dw else "conv", [x], out,
                         {"kernel": (kh, kw), "stride": (sh, sw), "pad": pad}, weight, out[2], dtype)

    def pool(self, name, x, op, k, s, p=(0, 0, 0, 0)):
        h, w, c = self.shape(x)
        kh, kw = (k, k) if isinstance(k, int) else k
        sh, sw = (s, s) if isinstance(s, int) else s
        out = (conv_out_size(h, kh, sh, p[0], p[2]), conv_out_size(w, kw, sw, p[1], p[3]), c)
        return self._add(name, op, [x], out, {"kernel": (kh, kw), "stride": (sh, sw), "pad": p},
                         channels=c if op == "avgpool" else None)

    def add(self, name, a, b):
        return self._add(name, "add", [a, b], self.shape(a), channels=1, kappa2=np.ones(1, np.int32))

    def linear(self, name, x, cout):
        k = int(np.prod(self.shape(x)))
        return self._add(name, "linear", [x], (1, 1, cout), weight=np.zeros((cout, k), np.int8), channels=cout)

    def decode(self, name, x):
        return self._add(name, "decode", [x], (4,), {"d_max_mm": 5000, "cell_px": 8}, dtype="int32",
                         lut=np.zeros((3, 256), np.uint8))

    def build(self, outputs=None) -> IntGraph:
        outputs = outputs or [self.layers[-1].output]
        return IntGraph(self.name, "input", outputs, dict(self.tensors), list(self.layers), {})


def fcnn_graph() -> IntGraph:
    """The FCNN's shapes (d2d_drone/models/fcnn.py at width 1, 160x160) + decode."""
    g = GraphBuilder("fcnn", (160, 160, 1))
    x = g.conv("conv1", "input", 8)
    x = g.conv("conv2", x, 8, s=2)
    x = g.conv("conv3", x, 16, s=2)
    x = g.conv("conv4", x, 32, s=2)
    x = g.conv("conv5", x, 32, k=1)
    x = g.conv("head", x, 3, k=1, dtype="int8")
    g.decode("decode", x)
    graph = g.build()
    graph.meta["arch"] = "fcnn"
    return graph


def residual_graph() -> IntGraph:
    """stem -> a -> b, add(stem, b) (skip over two layers) -> pool -> linear."""
    g = GraphBuilder("residual", (32, 32, 3))
    stem = g.conv("stem", "input", 16, s=2)
    a = g.conv("a", stem, 16)
    b = g.conv("b", a, 16, dtype="int8")
    r = g.add("res", stem, b)
    p = g.pool("gap", r, "avgpool", 16, 16)
    g.linear("fc", p, 10)
    return g.build()


def single_layer_graphs() -> dict[str, tuple[IntGraph, str]]:
    """One graph per layer kind the tiler handles: name -> (graph, layer to check)."""
    graphs = {}

    def one(kind, shape, make):
        g = GraphBuilder(kind, shape)
        name = make(g)
        graphs[kind] = (g.build(), name)

    one("conv3x3_s1", (37, 53, 8), lambda g: g.conv("c", "input", 24))
    one("conv3x3_s2", (37, 53, 8), lambda g: g.conv("c", "input", 16, s=2))
    one("conv5x5_asym", (29, 31, 4), lambda g: g.conv("c", "input", 12, k=5, s=(2, 1), p=(2, 1, 1, 2)))
    one("conv7x7_s2", (45, 45, 3), lambda g: g.conv("c", "input", 8, k=7, s=2))
    one("pointwise", (40, 40, 32), lambda g: g.conv("c", "input", 48, k=1))
    one("dwconv", (41, 39, 24), lambda g: g.conv("c", "input", 24, dw=True))
    one("dwconv_s2", (40, 40, 32), lambda g: g.conv("c", "input", 32, s=2, dw=True))
    one("maxpool", (40, 38, 16), lambda g: g.pool("c", "input", "maxpool", 3, 2, (1, 1, 1, 1)))
    one("avgpool", (36, 36, 24), lambda g: g.pool("c", "input", "avgpool", 2, 2))
    one("avgpool_global", (12, 10, 32), lambda g: g.pool("c", "input", "avgpool", (12, 10), 1))
    one("add", (30, 30, 24), lambda g: g.add("c", g.conv("pre", "input", 24, k=1), "input"))
    one("linear", (6, 10, 32), lambda g: g.linear("c", "input", 40))
    one("decode", (20, 20, 3), lambda g: g.decode("c", "input"))
    return graphs
