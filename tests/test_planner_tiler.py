"""L1 tiler: exact output cover, exact input halo and edge padding, L1 within budget, per layer kind.

Expected values are derived here from the op definitions (ir.py), independently of the tiler:
the input rows/columns a tile needs are collected element by element from its output windows.
"""
import math

import numpy as np
import pytest

from d2d_deploy import kernel_select
from d2d_deploy.errors import BudgetError
from d2d_deploy.planner.l1 import l1_usage
from d2d_deploy.planner.plan import plan_layer, plan_network
from d2d_deploy.targets import load_target
from planner_graphs import GraphBuilder, fcnn_graph, single_layer_graphs

GRAPHS = single_layer_graphs()
GRAPHS["linear"] = None  # rebuilt below with an input small enough for 4 KiB


def _linear_graph():
    g = GraphBuilder("linear", (4, 6, 32))
    g.linear("c", "input", 40)
    return g.build(), "c"


GRAPHS["linear"] = _linear_graph()


def needed_input(layer, in_shape, out_h, out_w):
    """Input rows/cols the windows of the outputs read (sets of indices, may be < 0 or >= size)."""
    if layer.op in ("linear", "decode"):
        return set(range(in_shape[0])), set(range(in_shape[1]))
    if layer.op == "add":
        return set(range(*out_h)), set(range(*out_w))
    (kh, kw), (sh, sw), (pt, pl, _, _) = layer.kernel, layer.stride, layer.pad
    rows = {oh * sh + i - pt for oh in range(*out_h) for i in range(kh)}
    cols = {ow * sw + j - pl for ow in range(*out_w) for j in range(kw)}
    return rows, cols


def check_tiles(graph, layer, tiles):
    in_shape = graph.in_shape(layer)
    out_shape = graph.out_shape(layer)
    if layer.op == "decode":
        out_shape = (1, 1, 4)
    count = np.zeros(out_shape, np.int64)
    for t in tiles:
        count[t.out_h[0]:t.out_h[1], t.out_w[0]:t.out_w[1], t.out_c[0]:t.out_c[1]] += 1
        rows, cols = needed_input(layer, in_shape, t.out_h, t.out_w)
        inside_r = [r for r in rows if 0 <= r < in_shape[0]]
        inside_c = [c for c in cols if 0 <= c < in_shape[1]]
        assert t.in_h == (min(inside_r), max(inside_r) + 1), (layer.op, t)
        assert t.in_w == (min(inside_c), max(inside_c) + 1), (layer.op, t)
        # zero rows/cols the kernel imagines: needed indices outside the tensor, per edge
        assert t.pad == (sum(r < 0 for r in rows), sum(c < 0 for c in cols),
                         sum(r >= in_shape[0] for r in rows), sum(c >= in_shape[1] for c in cols)), (layer.op, t)
        want_c = t.out_c if layer.op in ("dwconv", "avgpool", "maxpool", "add") else (0, in_shape[2])
        assert t.in_c == want_c
    assert (count == 1).all(), f"{layer.op}: output covered {count.min()}..{count.max()} times"


def expected_l1(graph, layer, tiles, target):
    """L1 bytes recomputed from the tile list: the largest tile of each buffer."""
    h, w, cin = graph.in_shape(layer)
    kh, kw = layer.kernel
    tc = max(t.out_c[1] - t.out_c[0] for t in tiles)
    n_in = 2 if layer.op == "add" else 1
    in_b = max((t.in_h[1] - t.in_h[0]) * (t.in_w[1] - t.in_w[0]) * (t.in_c[1] - t.in_c[0]) for t in tiles) * n_in
    out_elem = 4 if layer.op == "decode" else 1
    out_b = max((t.out_h[1] - t.out_h[0]) * (t.out_w[1] - t.out_w[0]) * (t.out_c[1] - t.out_c[0]) for t in tiles) * out_elem
    per_c = {"conv": kh * kw * cin, "dwconv": kh * kw, "linear": h * w * cin}.get(layer.op, 0)
    w_b = tc * per_c + (768 if layer.op == "decode" else 0)
    kl = 8 * tc if layer.op in ("conv", "dwconv", "linear", "avgpool") else 0
    scratch = kernel_select.scratch_bytes(layer.op, target["cores"])
    if kernel_select.pads_input(layer.op, layer.kernel, cin, layer.pad):
        # a tile's input lands with room for its padding: the largest padded input
        in_b = max((t.in_h[1] - t.in_h[0] + t.pad[0] + t.pad[2]) * (t.in_w[1] - t.in_w[0] + t.pad[1] + t.pad[3])
                   for t in tiles) * cin
    buffers = 2 if target["double_buffer"] and len(tiles) > 1 else 1
    word = lambda n: (n + 3) // 4 * 4  # noqa: E731  (L1 buffers are word-aligned)
    return buffers * (word(in_b // n_in) * n_in + word(out_b) + word(w_b) + kl) + word(scratch)


def walk_dma(graph, layer, tiles):
    """Bytes moved under the reuse rule, by walking the tiles in order."""
    h, w, cin = graph.in_shape(layer)
    kh, kw = layer.kernel
    per_c = {"conv": kh * kw * cin, "dwconv": kh * kw, "linear": h * w * cin}.get(layer.op, 0)
    per_c += 8 if layer.op in ("conv", "dwconv", "linear", "avgpool") else 0
    n_in = 2 if layer.op == "add" else 1
    total, prev = 0, None
    for t in tiles:
        size = lambda *rs: math.prod(b - a for a, b in rs)  # noqa: E731
        if prev is None or (t.in_h, t.in_w, t.in_c) != (prev.in_h, prev.in_w, prev.in_c):
            total += size(t.in_h, t.in_w, t.in_c) * n_in
        if prev is None or t.out_c != prev.out_c:
            total += size(t.out_c) * per_c + (768 if layer.op == "decode" else 0)
        total += size(t.out_h, t.out_w, t.out_c) * (4 if layer.op == "decode" else 1)
        prev = t
    return total


@pytest.mark.parametrize("budget", ["8k", "4k"])
@pytest.mark.parametrize("double_buffer", [True, False])
@pytest.mark.parametrize("kind", sorted(GRAPHS))
def test_tiles_cover_output_once_with_exact_halo(kind, budget, double_buffer):
    graph, name = GRAPHS[kind]
    target = load_target("gap8", {"l1": budget, "double_buffer": double_buffer})
    layer = graph.layer(name)
    lp = plan_layer(graph, layer, target)
    check_tiles(graph, layer, lp.tiles)
    assert lp.l1.total <= target["l1"]["tile_budget_bytes"]
    assert lp.l1.total == expected_l1(graph, layer, lp.tiles, target)
    assert lp.dma_bytes == walk_dma(graph, layer, lp.tiles)
    assert lp.l1 == l1_usage(graph, layer, lp.tile_shape, target)


@pytest.mark.parametrize("kind", ["conv3x3_s2", "conv5x5_asym", "dwconv", "maxpool", "add"])
@pytest.mark.parametrize("tile_shape", [(1, 1, 1), (3, 5, 4), (7, 2, 3), (8, 8, 8)])
@pytest.mark.parametrize("order", ["hwc", "chw"])
def test_make_tiles_geometry_and_dma_for_forced_shapes(kind, tile_shape, order):
    """Every tile shape (not only the searched one): edge tiles, both loop orders."""
    from d2d_deploy.planner.plan import _on_axis
    from d2d_deploy.planner.tiler import layer_geometry, make_tiles, search_axes, traffic

    graph, name = GRAPHS[kind]
    layer = graph.layer(name)
    geom = layer_geometry(graph, layer)
    shape = tuple(min(t, n) for t, n in zip(tile_shape, geom.out_shape))
    tiles = make_tiles(geom, shape, order)
    check_tiles(graph, layer, tiles)
    target = load_target("gap8", {})
    assert l1_usage(graph, layer, shape, target).total == expected_l1(graph, layer, tiles, target)
    # the search's analytic traffic for this shape equals a walk over the tiles
    axes = [_on_axis(ax, axis) for axis, ax in enumerate(search_axes(geom))]
    idx = [int(np.flatnonzero(ax.size.ravel() == s)[0]) if (ax.size.ravel() == s).any() else None
           for ax, s in zip(axes, shape)]
    if None not in idx:
        moved = traffic(geom, *axes, order)["bytes"]
        assert int(np.broadcast_to(moved, np.broadcast_shapes(*(a.size.shape for a in axes)))[tuple(idx)]) == \
            walk_dma(graph, layer, tiles)


def test_fcnn_plans_fit_and_tile_under_small_budgets():
    graph = fcnn_graph()
    for budget in ("36700", "8KiB", "4k"):
        target = load_target("gap8", {"l1": budget})
        plan = plan_network(graph, target)
        for layer, lp in zip(graph.layers, plan.layers):
            check_tiles(graph, layer, lp.tiles)
            assert lp.l1.total <= target["l1"]["tile_budget_bytes"]
        if budget == "4k":  # forced tiling: the 204,800 B conv1 output needs many tiles
            assert len(plan.layer("conv1").tiles) >= 50


def test_tile_shapes_follow_the_kernels_work_split():
    """conv1 (1 input channel: rows split over 8 cores) gets rows % 8 == 0; conv2 (general conv,
    C_in and C_out multiples of 4: (block, 4-channel group) items split over 8 cores, a row of w
    pixels in ceil(w / 4) blocks of 4 and 3 pixels) gets a multiple of 8 items."""
    graph = fcnn_graph()
    target = load_target("gap8", {})
    th, tw, tc = plan_layer(graph, graph.layer("conv1"), target).tile_shape
    assert th % 8 == 0 and tc % 4 == 0
    th, tw, tc = plan_layer(graph, graph.layer("conv2"), target).tile_shape
    assert (th * -(-tw // 4) * -(-tc // 4)) % 8 == 0 and tc % 4 == 0


def test_too_big_layer_names_layer_and_bytes():
    g = GraphBuilder("big", (16, 16, 256))
    g.conv("wide", "input", 8)
    graph = g.build()
    # Smallest tile 1x1x1 (several tiles, so double-buffered): input 3x3x256 = 2,304 (its window
    # with the padding: the input lands padded), output 1 (a 4-byte word), weights 2,304,
    # kappa/lambda 8 -> 2 x 4,620 = 9,240.
    with pytest.raises(BudgetError) as err:
        plan_layer(graph, graph.layer("wide"), load_target("gap8", {"l1": "4k"}))
    msg = str(err.value)
    assert "layer 'wide'" in msg and "9,240 B" in msg and "budget 4.0 KiB (4,096 B)" in msg
    assert "x2 for double buffering" in msg and "\n" not in msg
    with pytest.raises(BudgetError, match="4,620 B"):
        plan_layer(graph, graph.layer("wide"), load_target("gap8", {"l1": "4k", "double_buffer": False}))


def test_single_tile_layer_is_not_double_buffered():
    g = GraphBuilder("small", (8, 8, 8))
    g.conv("c", "input", 8)
    graph = g.build()
    lp = plan_layer(graph, graph.layer("c"), load_target("gap8", {}))
    assert len(lp.tiles) == 1 and lp.l1.buffers == 1
    # 8x8x8 in with room for its padding (10x10x8: the input lands padded) + 8x8x8 out + 8x72
    # weights + 8x8 kappa/lambda
    assert lp.l1.total == 10 * 10 * 8 + 512 + 576 + 64 and lp.l1.scratch_bytes == 0
