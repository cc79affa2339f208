"""GAP8 cycle ESTIMATE for a tiled layer (cluster cycles). A model, not a measurement.

It models the kernels of gap8_runtime as documented in gap8_runtime/include/d2d_kernels.h and
src/d2d_conv.c, src/d2d_conv_plane.c (built with D2D_USE_XPULP for GAP8). The constants below
are not fitted: each is a named count of the instructions the kernels execute (read off their
GVSoC instruction traces). What is fitted is one correction per conv kernel path and per other
op on top of them (calibration(): target["cost_fit"], written by bench/fit_cost_gvsoc.py --write
from GVSoC gap8_revc measurements of a fitting set of layers): stalls, cache misses and the tile
loop's cost that instruction counts miss. The kernel model:
- General and pointwise conv, "simd" path (Cin % 4 == 0, C_out % 4 == 0, tile rows of 4+
  pixels): each output row in blocks of 4 pixels x 4 output channels (the d2d_conv4x4 asm
  routine); a width that is not a multiple of 4 ends in one more block on the row's last 4
  pixels, overlapping the one before (ceil(tw / 4) blocks a row); (block, channel group)
  items dealt out to the cores in equal runs. Per 4 bytes of a window row: 8 loads + 16 sdotp
  = STEP_SIMD4 cycles for 64 MAC; per block and group FIRST_ROW_OVH4 (first row's loop, the
  outer loop's setup), SEGMENT_OVH4 per further window row, per output CONV4_REQUANT (mul,
  p.addN, clip), per pixel CONV4_STORE (two packs and one word store of 4 channels),
  GROUP4_OVH (kappa/lambda loads, pointer reloads and stores, the loop); BLOCK4_OVH per block
  (moving on to the next block, a share of the per-row call and its register saves).
- Other general and pointwise convs: interior pixels in
  blocks of CONV_BLOCK_PIXELS (3) output pixels x 4 output channels, the
  (block, channel group) work items dealt out to the cores in equal runs. Per 4 bytes of a
  window row (kw*Cin contiguous in HWC): one iteration of a hardware loop of 12 sdotp (4 int8
  MAC each) + 7 loads = STEP_SIMD cycles for 48 MAC (2.5 MAC/cycle per core) when Cin % 4 == 0
  (word-aligned rows); otherwise and for row leftovers, byte steps of STEP_SCALAR cycles for 12
  MAC. SEGMENT_OVH per window row (inner loop setup, the jump to the next row), GROUP_OVH per
  block and group (accumulator zeroing, kappa/lambda loads, pointers), CONV_REQUANT per output
  (mul, p.addN, clip, store), PIXEL_OVH per pixel (the block's pixel walk, the call of the
  channel-group loop and its register saves). C_out % 4 leftovers cost a full 4-channel group,
  except a last group of 3 channels with Cin % 4 == 0, which runs 3 channels x 4 pixels a block.
  Pixels whose window the padding clips run through the same blocked loop on shorter row
  segments and are costed as interior pixels; in the layers that pad their input
  (kernel_select.pads_input) they are interior pixels of the padded input, whose padding the
  tile loop zeroes in a fork of its own (TILE_OVH): the slowest core's share counted as one whole
  padding row of the tile's window (ZERO_WORD cycles a word) and ceil(rows / cores) rows'
  ends (ZERO_ROW each; d2d_zero_pad_hwc splits the rows).
- Single-input-channel 3x3 stride-1 conv (FCNN layer 1): output rows split over cores; pixels
  in pairs, one (unaligned) word per window row serving both against the packed weight rows
  and their copies moved up a lane; passes through a hardware loop over the channels. A core's
  rows go three at a time (5 input rows), 4 pixels a pass: C1_GROUP_PASS cycles per channel
  (8 loads, 36 sdotp, 12 requantizations) + C1_GROUP_PASS_OVH per pass and chunk of C1_CHUNK
  channels (its 10 row words, pointers); its last one or two rows alone, 8 pixels a pass:
  C1_PASS per channel (8 loads, 24 sdotp, 8 requantizations) + C1_PASS_OVH. The pairs after
  a row's last full pass C1_PAIR per channel + C1_PAIR_OVH; C1_ROW_OVH per row group or single
  row and chunk (setup, the words of passes that leave the row), C1_RECORD per channel and tile.
  Depthwise 3x3 stride-1: a sliding 3x3 window with the 9 weights in registers, PLANE_ELEM
  cycles per output element (+ PLANE_ROW_OVH per channel row); other depthwise shapes DW_MAC
  cycles per MAC + REQUANT.
- Max/average pool (split over output pixels): 2 cycles per window element (scalar) + REQUANT
  for average. Add (split over elements): ADD_ELEM cycles per element. Linear (split over
  output channels): 3 cycles per 4 MAC (sdotp + 2 loads). Decode (split over cells): the
  slowest core's share at DECODE_CELL cycles per cell, then the last core adds every core's sums
  (DECODE_SUMS_CORE per core) and divides; DECODE_FIXED for the split, the barrier and the four
  64-bit divisions (GVSoC gap8_revc trace of the FCNN's 20x20 decode on 8 cores).
- A tile costs its slowest core: H_out x W_out tiles whose pixel count is a multiple of
  cores x 3, C_out % 4 == 0 and Cin % 4 == 0 come out cheapest. TCDM bank conflicts slow
  multi-core compute by TCDM_CONTENTION; each tile pays TILE_OVH (team fork, barrier, kernel
  setup), each layer LAYER_OVH.
- DMA (target["dma"]): bytes / l2_l1_bytes_per_cycle + transfer_setup_cycles per DMA command +
  burst_overhead_cycles per contiguous chunk (rows of a 2D transfer; pixels when channels are
  tiled). Double-buffered: the DMA of tile i+1 (and the store of tile i-1) overlap tile i's
  compute, so a layer of n tiles costs d/n + max(c, d*(n-1)/n) (c, d: total compute and DMA
  cycles; the first load and last store are exposed); single-buffered: c + d.
- The peak is cores x 4 int8 MAC per cycle (one sdotp per core per cycle) = 32 MAC/cycle.
With these figures a 3x3 conv 16 -> 32 channels (34x34, unpadded) runs at ~15 MAC/cycle on 8
cores, FCNN layer 1 (one input channel) at ~7.7 MAC/cycle, the 3-channel head at ~4.
The calibration multiplies a conv layer's compute by its path's scale (plane / simd / scalar,
conv_path()) and any other layer's by its op's scale, adds a fitted cost per tile (per conv path;
one for the other ops), replaces
LAYER_OVH by a fitted cost per layer (one pair for conv, one for the other ops) and scales the
DMA cycles by a fitted factor (the target's dma.* figures are assumptions; GVSoC's cluster
reaches L2 at 4 B/cycle).
The clipped border windows of the convs that do not pad their input are costed as interior
pixels by the kernel model and priced per (pixel, 4-channel group) by the calibration
(clipped_window_items). Not modelled: instruction-cache misses (except as the calibration absorbs them), the FC side (camera, frame hand-over, cluster start-up) and L3 traffic; DMA rates are in cluster
cycles whatever the FC/cluster clock ratio. fps = cluster clock / estimated cycles per frame.
Functions are elementwise over numpy arrays (the planner's search evaluates many tilings).
"""
from __future__ import annotations

import numpy as np

from d2d_deploy.planner.tiler import AxisOptions, LayerGeometry

LABEL = "ESTIMATE"
CONV_BLOCK_PIXELS = 3  # D2D_CONV_BLOCK_PIXELS in gap8_runtime/include/d2d_kernels.h
STEP_SIMD = 19  # 4 window bytes x 4 channels x 3 pixels: 12 sdotp + 3 + 4 loads (hardware loop)
STEP_SCALAR = 19  # 1 window byte: 12 mac + 7 loads
SEGMENT_OVH = 2  # per window row of a block: inner lp.setup, the add to the next row
GROUP_OVH = 56  # per 4-channel group of a block: 12 accumulator zeroings, 8 kappa/lambda loads, pointers, reloads
PIXEL_OVH = 32  # per output pixel: a third of a block's pixel walk (3 pixels taken, channel range, call)
CONV_REQUANT = 4  # general conv: mul, p.addN (add + shift), p.clipu, store
STEP_SIMD4 = 24  # 4 window bytes x 4 channels x 4 pixels: 16 sdotp + 8 loads (hardware loop)
FIRST_ROW_OVH4 = 9  # per block and group: first row's count load, skip test, lp.setup; row end (3 loads, add, test); outer lp.setup
SEGMENT_OVH4 = 4  # per further window row: inner lp.setup, 2 loads, the add to the next row
CONV4_REQUANT = 3  # per output of a 4x4 block: mul, p.addN, p.clipu
CONV4_STORE = 3  # per pixel of a 4x4 block and group: pv.packhi.b, pv.packlo.b, p.sw (4 channels)
GROUP4_OVH = 24  # per 4x4 block and group: 8 kappa/lambda loads, 6 loads + 2 adds after the window, 2 loads + 2 stores of pointers, loop
BLOCK4_OVH = 28  # per 4x4 block: the move to the next block (19) and a share of the per-row call
REQUANT = 5  # other kernels: mul, add, shift, clamp, store
ZERO_WORD = 1  # d2d_zero_pad_hwc, per word of a padding row: d2d_zero_words' hardware loop (a store)
ZERO_ROW = 16  # per row of the padded input: its two ends (2 short hardware loops), the row walk
C1_CHUNK = 16  # D2D_C1_CHUNK in gap8_runtime/src/d2d_conv_plane.c: output channels per record set
C1_GROUP_PASS = 92  # single-input-channel 3x3, per channel of a 3-row x 4-pixel pass: 8 loads + 36 sdotp + 12 x (mul, p.addN, p.clipu, p.sb)
C1_GROUP_PASS_OVH = 38  # per such pass: its 10 row words (unaligned loads), 5 row pointers, constants reloaded, loop
C1_PASS = 64  # per channel of a 1-row x 8-pixel pass: 8 loads + 24 sdotp + 8 x (mul, p.addN, p.clipu, p.sb)
C1_PASS_OVH = 40  # per such pass: its 12 row words, 3 row pointers, constants reloaded, loop
C1_PAIR = 22  # per channel of a pair after the last full pass: 8 loads + 6 sdotp + 2 x 4
C1_PAIR_OVH = 40  # per such pair: its 3 row words moved into the row
C1_ROW_OVH = 160  # per row group or single row: setup, the words of a pass that leaves the row
C1_RECORD = 30  # per channel and tile: its record (3 packed weight rows, their moved copies, kappa, lambda)
PLANE_ELEM = 18  # depthwise sliding 3x3 window: 3 loads + 9 mac + requant + pointer bumps
PLANE_ROW_OVH = 40  # per channel row: 9 weights x kappa, row pointers
DW_MAC = 3
ROW_OVH = 20
ADD_ELEM = 8
LINEAR_STEP = 3  # per 4 input bytes: sdotp + 2 loads
TILE_OVH = 300
LAYER_OVH = 1000
TCDM_CONTENTION = 1.10
DECODE_CELL = 30  # 3 map bytes, 3 table bytes, 6 sums (3 mul): 22 instructions + the loop's taken branch
DECODE_SUMS_CORE = 90  # one core's 7 int64 sums added by the last core (cold code: each line an icache miss)
DECODE_FIXED = 1900  # the split's divisions, the row segments, the barrier, 4 x __divdi3 (~150 each, cold)
# The paper's measurement of its FCNN with DORY on GAP8 (Crupi et al., ICRA 2024).
PAPER_REFERENCE = {"cycles_per_frame": 4_400_000, "fps": 39.0, "cluster_mhz": 175,
                   "source": "Crupi et al., ICRA 2024: FCNN deployed with DORY on GAP8, measured"}


def _ceil_div(a, b):
    return -(-a // b)


def uses_plane(geom: LayerGeometry) -> bool:
    """The sliding-window kernels: 3x3 stride 1 with one input channel, or depthwise."""
    return (geom.kernel, geom.stride) == ((3, 3), (1, 1)) and (geom.op == "dwconv" or
                                                               (geom.op == "conv" and geom.in_shape[2] == 1))


def _conv_block_group(geom: LayerGeometry) -> int:
    """Cycles of one 4-channel x 3-pixel block of the direct conv (interior pixels)."""
    kh, kw = geom.kernel
    cin = geom.in_shape[2]
    seg = kw * cin
    simd_bytes = (seg // 4) * 4 if cin % 4 == 0 else 0
    steps = (simd_bytes // 4) * STEP_SIMD + (seg - simd_bytes) * STEP_SCALAR
    return kh * (SEGMENT_OVH + steps) + 4 * CONV_BLOCK_PIXELS * CONV_REQUANT + GROUP_OVH


def _conv4x4_block_group(geom: LayerGeometry) -> int:
    """Cycles of one 4-channel x 4-pixel block of the simd path (Cin % 4 == 0)."""
    kh, kw = geom.kernel
    words = kw * geom.in_shape[2] // 4
    return (kh * words * STEP_SIMD4 + FIRST_ROW_OVH4 + (kh - 1) * SEGMENT_OVH4 + 16 * CONV4_REQUANT
            + 4 * CONV4_STORE + GROUP4_OVH)


def _conv_tile(geom: LayerGeometry, th, tw, tc, cores):
    """The slowest core's share: equal runs of (block, 4-channel group) items. On the simd path
    with C_out % 4 == 0: ceil(tw / 4) 4-pixel blocks a row. Otherwise 3-pixel blocks; with
    C_in % 4 == 0 a last group of 3 channels runs 4 pixels a block (3 channels x 4 pixels: the
    same loads and dot products as a 4 x 3 block), so its items cost 3/4 of a block."""
    groups = _ceil_div(tc, 4)
    blocks = _ceil_div(th * tw, CONV_BLOCK_PIXELS)
    block = _conv_block_group(geom)
    work = _ceil_div(blocks * groups, cores) * block
    if geom.in_shape[2] % 4 != 0:
        return work + _ceil_div(th * tw, cores) * PIXEL_OVH
    blocks3 = work - (tc % 4 == 3) * (_ceil_div(blocks, cores) * block // 4) + _ceil_div(th * tw, cores) * PIXEL_OVH
    per_row = _ceil_div(tw, 4)
    blocks4 = (_ceil_div(th * per_row * groups, cores) * _conv4x4_block_group(geom)
               + _ceil_div(th * per_row, cores) * BLOCK4_OVH)
    return np.where((tw >= 4) & (tc % 4 == 0), blocks4, blocks3)


def _c1_rows(rows, tw, tc):
    """Cycles of the single-input-channel kernel's rows on one core: rows // 3 groups of 3, the
    rest alone (see module docstring)."""
    chunks = _ceil_div(tc, C1_CHUNK)

    def pairs(n):
        return _ceil_div(n, 2) * (tc * C1_PAIR + chunks * C1_PAIR_OVH)

    group = ((tw // 4) * (tc * C1_GROUP_PASS + chunks * C1_GROUP_PASS_OVH) + 3 * pairs(tw % 4)
             + chunks * C1_ROW_OVH)
    single = (tw // 8) * (tc * C1_PASS + chunks * C1_PASS_OVH) + pairs(tw % 8) + chunks * C1_ROW_OVH
    return (rows // 3) * group + (rows % 3) * single


def tile_compute_cycles(geom: LayerGeometry, th, tw, tc, cores: int):
    """Cycles of one tile's kernel call on the slowest core (interior path), incl. TILE_OVH."""
    kh, kw = geom.kernel
    rows = _ceil_div(th, cores)
    pixels = _ceil_div(th * tw, cores)
    if geom.op == "conv" and uses_plane(geom):
        work = _c1_rows(rows, tw, tc) + tc * C1_RECORD
    elif geom.op == "dwconv" and uses_plane(geom):
        work = rows * tc * (tw * PLANE_ELEM + PLANE_ROW_OVH)
    elif geom.op == "conv":
        work = _conv_tile(geom, th, tw, tc, cores)
        if geom.pads_input:
            window_h, window_w = geom.window(th, tw)
            work = (work + window_w * geom.in_shape[2] // 4 * ZERO_WORD + _ceil_div(window_h, cores) * ZERO_ROW
                    + TILE_OVH)
    elif geom.op == "dwconv":
        work = rows * (tw * tc * (kh * kw * DW_MAC + REQUANT) + ROW_OVH)
    elif geom.op == "maxpool":
        work = pixels * tc * (kh * kw * 2 + 2)
    elif geom.op == "avgpool":
        work = pixels * tc * (kh * kw * 2 + REQUANT)
    elif geom.op == "add":
        work = _ceil_div(th * tw * tc, cores) * ADD_ELEM
    elif geom.op == "linear":
        k = geom.macs_per_output
        work = _ceil_div(tc, cores) * ((k // 4) * LINEAR_STEP + (k % 4) * 3 + REQUANT + ROW_OVH)
    elif geom.op == "decode":
        return (_ceil_div(geom.in_shape[0] * geom.in_shape[1], cores) * DECODE_CELL + cores * DECODE_SUMS_CORE
                + DECODE_FIXED + TILE_OVH)
    else:
        raise ValueError(f"no cost model for op '{geom.op}'")
    return (TCDM_CONTENTION if cores > 1 else 1.0) * work + TILE_OVH


def compute_total(geom: LayerGeometry, h: AxisOptions, w: AxisOptions, c: AxisOptions, cores: int):
    """Compute cycles of all tiles: per axis the full tiles and the shorter last one."""
    total = 0
    for th, nh in ((h.size, h.n_full), (h.rem, h.rem > 0)):
        for tw, nw in ((w.size, w.n_full), (w.rem, w.rem > 0)):
            for tc, nc in ((c.size, c.n_full), (c.rem, c.rem > 0)):
                total = total + nh * nw * nc * tile_compute_cycles(geom, th, tw, tc, cores)
    return total


def dma_cycles(traffic: dict, target: dict):
    dma = target["dma"]
    return (traffic["bytes"] / dma["l2_l1_bytes_per_cycle"] + traffic["transfers"] * dma["transfer_setup_cycles"]
            + traffic["bursts"] * dma["burst_overhead_cycles"])


CONV_PATHS = ("plane", "simd", "scalar")  # conv_path's values: one calibration scale each


def conv_path(geom: LayerGeometry) -> str:
    """Which kernel path a conv layer's interior takes: "plane" (single input channel, 3x3 s1),
    "simd" (window rows in whole words and output channels in groups of 4, or a last group of 3:
    the Xpulp block loops) or "scalar" (the byte loop: C_in not a multiple of 4, or C_out % 4 is 1
    or 2)."""
    if uses_plane(geom):
        return "plane"
    return "simd" if geom.in_shape[2] % 4 == 0 and geom.out_shape[2] % 4 in (0, 3) else "scalar"


OTHER_OPS = ("dwconv", "maxpool", "avgpool", "add", "linear", "decode")  # one calibration scale each


def _unclipped(n_out: int, n_in: int, kernel: int, stride: int, pad_lo: int) -> int:
    """Outputs along one axis whose window lies inside the input (first o*stride - pad_lo >= 0)."""
    first = _ceil_div(pad_lo, stride)
    last = min(n_out - 1, (n_in + pad_lo - kernel) // stride)
    return max(0, last - first + 1)


def clipped_window_items(geom: LayerGeometry) -> int:
    """(output pixel, 4-channel group) items whose window the padding clips, on the conv layers
    whose kernel clips them itself: not the plane path (its own edge handling) and not a layer
    that pads its input (kernel_select.pads_input: no window of its padded input is clipped). The kernel
    model costs them as interior pixels; the calibration prices each item's extra work (the
    border walk's per-class setup and shorter row segments: conv_border_cycles)."""
    if geom.op != "conv" or not any(geom.pad) or uses_plane(geom) or geom.pads_input:
        return 0
    (h_in, w_in, _), (h_out, w_out, c_out) = geom.in_shape, geom.out_shape
    inside = (_unclipped(h_out, h_in, geom.kernel[0], geom.stride[0], geom.pad[0])
              * _unclipped(w_out, w_in, geom.kernel[1], geom.stride[1], geom.pad[1]))
    return (h_out * w_out - inside) * _ceil_div(c_out, 4)


def calibration(geom: LayerGeometry, target: dict) -> dict:
    """The target's fit of this layer's kernel model to GVSoC (target["cost_fit"]), or the identity.

    bench/fit_cost_gvsoc.py --write fits it: a layer's calibrated compute is scale x the kernel
    model's compute + per_tile_cycles x tiles, per_layer_cycles replaces LAYER_OVH, and its DMA
    cycles (dma_cycles, from the target's assumed dma.* figures) are multiplied by dma_scale.
    A conv layer takes its conv path's scale (conv_scale) and cost per tile (conv_per_tile_cycles:
    each path runs its own code once per tile, so each refills the instruction cache differently)
    and the conv cost per layer, plus conv_border_cycles per clipped_window_items; every other op
    its own scale (op_scale) and the costs per tile and layer fitted on those ops.
    """
    fit = target.get("cost_fit")
    if fit is None:
        return {"scale": 1.0, "per_tile_cycles": 0.0, "per_layer_cycles": LAYER_OVH, "dma_scale": 1.0}
    if geom.op == "conv":
        path = conv_path(geom)
        return {"scale": fit["conv_scale"][path], "per_tile_cycles": fit["conv_per_tile_cycles"][path],
                "per_layer_cycles": fit["conv_per_layer_cycles"] + fit["conv_border_cycles"] * clipped_window_items(geom),
                "dma_scale": fit["dma_scale"]}
    return {"scale": fit["op_scale"][geom.op], "per_tile_cycles": fit["op_per_tile_cycles"],
            "per_layer_cycles": fit["op_per_layer_cycles"], "dma_scale": fit["dma_scale"]}


def calibrated_compute(compute, n_tiles, fit: dict):
    """The kernel model's compute cycles of a layer corrected by its calibration (see calibration)."""
    return fit["scale"] * compute + fit["per_tile_cycles"] * n_tiles


def layer_cycles(compute, dma, n_tiles, double_buffered: bool, per_layer_cycles=LAYER_OVH):
    """Total cycles of a layer from its compute and DMA totals (see module docstring)."""
    if double_buffered:
        overlapped = dma / n_tiles + np.maximum(compute, dma * (n_tiles - 1) / n_tiles)
        return per_layer_cycles + np.where(n_tiles > 1, overlapped, compute + dma)
    return per_layer_cycles + compute + dma


def peak_macs_per_cycle(target: dict) -> int:
    return target["cores"] * target.get("simd_macs_per_core_cycle", 4)
