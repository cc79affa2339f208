"""GAP8 cost model (an ESTIMATE): pinned figures for two reference shapes, and its shape logic.

The pinned numbers are worked out here by hand from the documented per-instruction figures
in d2d_deploy/planner/cost.py; changing any constant or formula makes them fail on purpose.
"""
import pytest

from d2d_deploy.planner import cost
from d2d_deploy.planner.plan import plan_layer, plan_network
from d2d_deploy.planner.tiler import layer_geometry
from d2d_deploy.targets import load_target
from planner_graphs import GraphBuilder, fcnn_graph


def geom_of(graph, name):
    return layer_geometry(graph, graph.layer(name))


def test_pinned_fcnn_conv2_full_layer_tile():
    # conv2: 160x160x8 -> 80x80x8, 3x3 s2, the simd path in 4-channel x 4-pixel blocks. Window
    # row = 3 x 8 = 24 bytes = 6 steps of 24 cycles: 3 rows x 6 x 24 = 432, + 9 (first row) +
    # 2 x 4 (further rows) + 16 x 3 requant + 4 x 3 stores + 24 = 533 per block and group.
    # Rows of 80 pixels: 20 blocks, no tail; 80 x 20 blocks x 2 groups = 3,200 items / 8 cores =
    # 400 x 533 = 213,200, + 1,600 blocks / 8 = 200 x 28 = 5,600: 218,800. conv2 is padded, so
    # its input lands with room for its padding, which the tile loop zeroes: a window of (80 - 1) x 2
    # + 3 = 161 x 161 pixels x 8 bytes, one whole padding row (322 words x 1 cycle) and a core's
    # 21 of the 161 rows' ends (21 x 16), + 300 for that fork: 219,758; x 1.10 TCDM contention
    # + 300 tile overhead = 242,033.8.
    g = geom_of(fcnn_graph(), "conv2")
    assert cost.tile_compute_cycles(g, 80, 80, 8, 8) == pytest.approx(242_033.8)
    # on one core: no contention, all 3,200 items and 1,600 blocks, all 161 rows of the copy
    assert cost.tile_compute_cycles(g, 80, 80, 8, 1) == pytest.approx(3200 * 533 + 1600 * 28 + 322 + 161 * 16 + 300
                                                                      + 300)
    # a row of 42 pixels: 10 blocks of 4 and one more on its last 4 pixels (overlapping the
    # 10th): 10 rows x 11 blocks x 2 groups = 220 items / 8 = 28 x 533; 110 blocks / 8 = 14 x 28;
    # the padding: a row of 85 pixels (170 words), 3 of the 21 rows' ends; x 1.10 + 300. 41
    # pixels: the same 11 blocks a row, rows of 83 pixels; 5 pixels: 2 blocks a row, 17 rows
    # of 11 pixels.
    assert cost.tile_compute_cycles(g, 10, 42, 8, 8) == pytest.approx(1.10 * (28 * 533 + 14 * 28 + 170 + 3 * 16 + 300)
                                                                      + 300)
    assert cost.tile_compute_cycles(g, 10, 41, 8, 8) == pytest.approx(1.10 * (28 * 533 + 14 * 28 + 166 + 3 * 16 + 300)
                                                                      + 300)
    assert cost.tile_compute_cycles(g, 8, 5, 8, 8) == pytest.approx(1.10 * (4 * 533 + 2 * 28 + 22 + 3 * 16 + 300) + 300)


def test_pinned_fcnn_conv5_full_layer_tile():
    # conv5: 1x1, 32 -> 32 on 20x20. Window = 32 bytes = 8 steps of 24: 192 + 9 + 48 + 12 + 24 =
    # 285 per 4x4 block and group; 20 rows x 5 blocks x 8 groups = 800 items / 8 = 100 x 285 =
    # 28,500, + 100 blocks / 8 = 13 x 28 = 364: 28,864; x 1.10 + 300 = 32,050.4.
    g = geom_of(fcnn_graph(), "conv5")
    assert cost.tile_compute_cycles(g, 20, 20, 32, 8) == pytest.approx(32_050.4)


def test_pinned_single_channel_layer1_tile():
    # conv1: 3x3 s1, 1 -> 8: the single-input-channel kernel, rows over cores: 8 rows / 8 = 1 row
    # per core of 160 pixels = 20 passes of 8, no pair left, one chunk of records: 20 x (8 x 64
    # + 40) + 160 = 11,200, + 8 records x 30 = 11,440; x 1.10 + 300 = 12,884.
    g = geom_of(fcnn_graph(), "conv1")
    assert cost.tile_compute_cycles(g, 8, 160, 8, 8) == pytest.approx(12_884)
    # 13 pixels (1 pass + 3 pairs, the last a single pixel), 20 channels (2 record chunks), 2 rows
    # on one core: 2 x (1 x (20 x 64 + 2 x 40) + 3 x (20 x 22 + 2 x 40) + 2 x 160) = 6,480,
    # + 20 x 30 = 7,080 (no contention on one core) + 300 = 7,380.
    assert cost.tile_compute_cycles(g, 2, 13, 20, 1) == pytest.approx(7_380)
    # three rows go together, 4 pixels a pass: 3 x 13 pixels, 20 channels, one core: 3 passes
    # x (20 x 92 + 2 x 38) + 3 rows x 1 pair x (20 x 22 + 2 x 40) + 2 x 160 = 7,628, + 600 + 300
    assert cost.tile_compute_cycles(g, 3, 13, 20, 1) == pytest.approx(8_528)
    # the FCNN's planned tile, 24x80x8 on 8 cores: 3 rows per core = one group of 20 passes:
    # 20 x (8 x 92 + 38) + 160 + 8 x 30 = 15,880; x 1.10 + 300 = 17,768
    assert cost.tile_compute_cycles(g, 24, 80, 8, 8) == pytest.approx(17_768)


def test_double_buffered_layer_time():
    # one tile: nothing overlaps; many tiles: max(compute, dma) + one tile's DMA
    assert cost.layer_cycles(1000, 400, 1, True) == cost.LAYER_OVH + 1400
    assert cost.layer_cycles(1000, 400, 4, True) == cost.LAYER_OVH + 100 + 1000
    assert cost.layer_cycles(1000, 4000, 4, True) == cost.LAYER_OVH + 1000 + 3000
    assert cost.layer_cycles(1000, 400, 4, False) == cost.LAYER_OVH + 1400


def test_dma_cycles_from_bytes_and_bandwidth():
    target = load_target("gap8", {})
    moved = {"bytes": 8000, "transfers": 3, "bursts": 10}
    assert cost.dma_cycles(moved, target) == 8000 / 8 + 3 * 30 + 10 * 2


def test_shape_sensitivity():
    # the kernel model's own rates (the GVSoC calibration, tested below, scales them per path)
    target = {k: v for k, v in load_target("gap8", {}).items() if k != "cost_fit"}

    def rate(in_shape, cout, pad=None):
        g = GraphBuilder("shape", in_shape)
        g.conv("c", "input", cout, p=pad)
        return plan_layer(g.build(), g.layers[0], target).est["mac_per_cycle"]

    valid = (0, 0, 0, 0)
    favourable = rate((34, 34, 32), 64, valid)  # 3x3, 32 -> 64
    assert 13 < favourable < 20
    assert rate((34, 34, 1), 8, valid) < favourable / 2  # one input channel: 9 MAC in 3 sdotp per output
    assert rate((34, 34, 32), 2, valid) < favourable / 1.2  # few output channels
    assert rate((34, 34, 32), 3, valid) > rate((34, 34, 32), 2, valid)  # a last group of 3: 3 x 4 blocks
    assert rate((34, 34, 30), 64, valid) < favourable / 2  # Cin % 4 != 0: no SIMD
    g = GraphBuilder("shape", (34, 34, 32))
    g.conv("c", "input", 64, p=valid)
    geom = layer_geometry(g.build(), g.layers[0])
    # 24 pixels per tile (rows of 3: 3-pixel blocks) split evenly over 8 cores; 25 pixels in rows
    # of 5 leave a 3-pixel block for one pixel per row
    assert cost.tile_compute_cycles(geom, 8, 3, 64, 8) / 24 < cost.tile_compute_cycles(geom, 5, 5, 64, 8) / 25
    # C_out % 4 leftovers of 1 or 2 cost a whole 4-channel group, a last group of 3 less
    assert cost.tile_compute_cycles(geom, 8, 3, 2, 8) == cost.tile_compute_cycles(geom, 8, 3, 4, 8)
    assert cost.tile_compute_cycles(geom, 8, 3, 3, 8) < cost.tile_compute_cycles(geom, 8, 3, 4, 8)


def test_calibration_scales_the_kernel_model_per_conv_path_and_per_op():
    # single-buffered, so both plans take one tile (nothing to overlap)
    base = {k: v for k, v in load_target("gap8", {"double_buffer": False}).items() if k != "cost_fit"}
    op_scale = {op: 7.0 for op in cost.OTHER_OPS} | {"maxpool": 4.0}
    fitted = {**base, "cost_fit": {"conv_scale": {"plane": 3.0, "simd": 2.0, "scalar": 5.0},
                                   "conv_per_tile_cycles": {"plane": 400, "simd": 100, "scalar": 900}, "conv_per_layer_cycles": 50, "conv_border_cycles": 0,
                                   "op_scale": op_scale, "op_per_tile_cycles": 30, "op_per_layer_cycles": 20,
                                   "dma_scale": 3.0}}
    g = GraphBuilder("calib", (20, 20, 8))
    g.conv("c", "input", 8)
    g.pool("p", "c", "maxpool", (2, 2), (2, 2))
    graph = g.build()
    conv, conv_fit = (plan_layer(graph, graph.layer("c"), t) for t in (base, fitted))
    assert len(conv.tiles) == len(conv_fit.tiles) == 1
    model = conv.est["compute_cycles"]  # uncalibrated: the kernel model itself
    assert conv_fit.est["model_compute_cycles"] == model
    assert conv_fit.est["compute_cycles"] == pytest.approx(2.0 * model + 100, abs=1)  # simd path's: 8 -> 8
    assert conv_fit.est["dma_cycles"] == pytest.approx(3.0 * conv.est["dma_cycles"], abs=1)
    assert conv_fit.est["cycles"] == pytest.approx(50 + 2.0 * model + 100 + 3.0 * conv.est["dma_cycles"], abs=1)
    assert conv.est["cycles"] == pytest.approx(cost.LAYER_OVH + model + conv.est["dma_cycles"], abs=1)
    pool, pool_fit = (plan_layer(graph, graph.layer("p"), t) for t in (base, fitted))
    assert len(pool.tiles) == len(pool_fit.tiles) == 1
    pool_model = pool.est["compute_cycles"]
    assert pool_fit.est["compute_cycles"] == pytest.approx(4.0 * pool_model + 30, abs=1)  # maxpool's scale
    assert pool_fit.est["cycles"] == pytest.approx(20 + 4.0 * pool_model + 30 + 3.0 * pool.est["dma_cycles"], abs=1)


def test_clipped_window_items_count_the_border_the_kernel_walks_itself():
    def items(in_shape, cout, k=3, s=1, p=None):
        g = GraphBuilder("border", in_shape)
        g.conv("c", "input", cout, k=k, s=s, p=p)
        return cost.clipped_window_items(layer_geometry(g.build(), g.layers[0]))

    # 3x3 s1 pad 1 on 5x5: the inner 3x3 outputs are whole windows, the other 16 clipped; C_out 6
    # is 2 channel groups
    assert items((5, 5, 3), 6) == 16 * 2
    # 3x3 s2 pad 1 on 9x13 -> 5x7: rows 1..3 and columns 1..5 are inside (row 4 reads input row
    # 9, the padding): 35 - 3 x 5 = 20 outputs, one group
    assert items((9, 13, 3), 4, s=2) == 20
    assert items((5, 5, 3), 6, p=(0, 0, 0, 0)) == 0  # no padding
    assert items((5, 5, 8), 6) == 0  # C_in % 4 == 0: the input is copied with its zeros (pads_input)
    assert items((5, 5, 1), 6) == 0  # the plane path
    fitted = load_target("gap8", {})
    fitted["cost_fit"] = {**fitted["cost_fit"], "conv_border_cycles": 10.0}
    g = GraphBuilder("border", (5, 5, 3))
    g.conv("c", "input", 6)
    geom = layer_geometry(g.build(), g.layers[0])
    assert cost.calibration(geom, fitted)["per_layer_cycles"] == fitted["cost_fit"]["conv_per_layer_cycles"] + 320


def test_conv_path_names_the_kernel_loop():
    def path(in_shape, cout, k=3):
        g = GraphBuilder("path", in_shape)
        g.conv("c", "input", cout, k=k)
        return cost.conv_path(layer_geometry(g.build(), g.layers[0]))

    assert path((16, 16, 1), 8) == "plane"
    assert path((16, 16, 8), 8) == "simd"
    assert path((16, 16, 8), 3) == "simd" and path((16, 16, 8), 7) == "simd"  # a last group of 3: CONV3X4
    assert path((16, 16, 3), 8) == "scalar" and path((16, 16, 8), 5) == "scalar" and path((16, 16, 8), 2) == "scalar"
    fit = load_target("gap8", {})["cost_fit"]
    assert set(fit["conv_scale"]) == set(fit["conv_per_tile_cycles"]) == {"plane", "simd", "scalar"}


def test_network_estimate_and_paper_reference():
    target = load_target("gap8", {})
    plan = plan_network(fcnn_graph(), target)
    cycles = plan.est["cycles_per_frame"]
    assert cycles == sum(lp.est["cycles"] for lp in plan.layers)
    assert plan.est["fps_by_op_point"]["high"] == pytest.approx(175e6 / cycles)
    assert plan.est["fps_by_op_point"]["low"] == pytest.approx(25e6 / cycles)
    assert plan.est["total_macs"] == 9_664_000
    assert plan.est["label"] == "ESTIMATE" and all(lp.est["label"] == "ESTIMATE" for lp in plan.layers)
    # not tuned to the paper's 4.4 Mcycles: only require the same order of magnitude
    assert 0.3e6 < cycles < 20e6
