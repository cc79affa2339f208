"""Per-layer tile-loop parameters, computed in Python so the C only follows tables.

For each layer of the plan this module derives what the generic C tile loop needs:
  - the tile table: kernel geometry of every tile (input/output tile dims, edge padding,
    first output channel) and the DMA descriptors that move its input in and its output
    out (L2 offset, chunks, strides; collapsed to fewer, longer chunks where contiguous);
  - whether a tile must (re)load its weights and kappa/lambda into its L1 slot (slots
    alternate when double-buffered; a slot that already holds the right channels is reused);
  - the L1 layout of the layer: offsets of every buffer of each slot, from the plan's
    L1Usage sizes (the planner's one formula), each buffer 4-byte aligned.
It also checks that a plan fits the graph (names, ops, tile bounds, buffer sizes), so a
plan.json made for another model or target fails here with one line, not in the C.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

from d2d_deploy import kernel_select
from d2d_deploy.errors import D2DError
from d2d_deploy.ir import KAPPA_LAMBDA_BYTES_PER_CHANNEL, KAPPA_LAMBDA_OPS, WINDOW_OPS, IntGraph, Layer, weights_per_channel
from d2d_deploy.planner.l1 import align_l1
from d2d_deploy.planner.types import LayerPlan, NetworkPlan, Tile

PARAM_OPS = KAPPA_LAMBDA_OPS + ("decode",)  # ops that DMA constants per tile (decode: its LUT)
MAX_U16 = 65535  # GAP8 cluster DMA: bytes of one copy, 2D stride; also the tile table's uint16 fields
MAX_U8 = 255


def c_ident(name: str) -> str:
    """A C identifier from a layer name ("backbone.conv3" -> "backbone_conv3")."""
    ident = re.sub(r"[^0-9A-Za-z_]", "_", name)
    return ident if re.match(r"[A-Za-z_]", ident) else "_" + ident


def layer_ids(graph: IntGraph) -> list[str]:
    """Unique C ids, execution-ordered and index-prefixed: l00_conv1, l01_conv2, ..."""
    width = max(2, len(str(len(graph.layers) - 1)))
    return [f"l{i:0{width}d}_{c_ident(layer.name)}" for i, layer in enumerate(graph.layers)]


@dataclass(frozen=True)
class Xfer:
    """One L2<->L1 copy: n_outer 2D copies of `count` chunks of `chunk` bytes.

    Chunk k of 2D copy o is at L2 byte l2_off + o*outer_stride + k*stride and lands
    contiguously in L1 at (o*count + k)*chunk. Contiguous ranges are merged first, so a
    full-width tile is one 2D copy and a whole tensor one 1D copy (count 1).
    """

    l2_off: int
    n_outer: int
    outer_stride: int
    count: int
    chunk: int
    stride: int

    @property
    def nbytes(self) -> int:
        return self.n_outer * self.count * self.chunk


def box_xfer(shape: tuple[int, ...], elem: int, h: tuple[int, int], w: tuple[int, int],
             c: tuple[int, int]) -> Xfer:
    """The copy of the box rows h x cols w x channels c of an HWC tensor (elem bytes each)."""
    H, W, C = shape
    nh, nw, nc = h[1] - h[0], w[1] - w[0], c[1] - c[0]
    off = ((h[0] * W + w[0]) * C + c[0]) * elem
    row, px = W * C * elem, C * elem
    if nc == C and nw == W:  # whole rows: one contiguous block
        return Xfer(off, 1, 0, 1, nh * nw * nc * elem, 0)
    if nc == C:  # each row of the box is contiguous
        return Xfer(off, 1, 0, nh, nw * nc * elem, row) if nh > 1 else Xfer(off, 1, 0, 1, nw * nc * elem, 0)
    if nh == 1:  # one row of pixels, a channel slice each
        return Xfer(off, 1, 0, nw, nc * elem, px) if nw > 1 else Xfer(off, 1, 0, 1, nc * elem, 0)
    return Xfer(off, nh, row, nw, nc * elem, px)


@dataclass(frozen=True)
class TileRow:
    """One entry of a layer's C tile table (d2d_tile_t)."""

    in_dims: tuple[int, int, int]  # input tile (h, w, c) as the kernel sees it
    out_dims: tuple[int, int, int]
    pad: tuple[int, int, int, int]
    c0: int  # first output channel of the tile (weight / kappa / lambda row)
    in_slot: int
    load_in: int  # 1: DMA the input into in_slot first
    w_slot: int
    load_params: int  # 1: DMA weights and kappa/lambda (decode: the LUT) into w_slot first
    out_slot: int
    xin: Xfer
    xout: Xfer


@dataclass(frozen=True)
class L1Layout:
    """Byte offsets (from the L1 block start) of each slot's buffers; scratch comes last."""

    kl: tuple[int, ...]  # per slot: kappa[tc] then lambda[tc] (int32)
    w: tuple[int, ...]
    x0: tuple[int, ...]  # first input
    x1: tuple[int, ...]  # second input (add), else equal to x0
    y: tuple[int, ...]
    scratch: int  # the kernel's work memory (kernel_select.scratch_bytes; decode's per-core sums), one, not per slot
    total: int  # bytes of L1 this layer occupies (the plan's total + alignment padding)


@dataclass
class LayerSource:
    """Everything the layer template and network.c need about one layer."""

    index: int
    cid: str
    layer: Layer
    plan: LayerPlan
    tiles: list[TileRow]
    l1: L1Layout
    weight_row: int  # bytes of one output channel's weights


def params_bytes(layer: Layer, in_shape, n_ch: int) -> tuple[int, int]:
    """(weight bytes, kappa/lambda bytes) of a tile with n_ch output channels."""
    kl = KAPPA_LAMBDA_BYTES_PER_CHANNEL * n_ch if layer.op in KAPPA_LAMBDA_OPS else 0
    return weights_per_channel(layer.op, layer.kernel, tuple(in_shape)) * n_ch, kl


def _plan_error(layer: Layer, what: str) -> D2DError:
    return D2DError(f"plan: layer '{layer.name}' ({layer.op}): {what}; re-plan for this model")


def check_plan(graph: IntGraph, plan: NetworkPlan) -> None:
    """The plan belongs to this graph: same layers in the same order, tiles in bounds."""
    names = [lp.name for lp in plan.layers]
    if names != [layer.name for layer in graph.layers]:
        raise D2DError(f"plan: layers {names[:4]}... do not match the model's "
                       f"{[layer.name for layer in graph.layers][:4]}...; re-plan for this model")
    for layer, lp in zip(graph.layers, plan.layers):
        if lp.op != layer.op:
            raise _plan_error(layer, f"planned as '{lp.op}'")
        if not lp.tiles:
            raise _plan_error(layer, "has no tiles")
        if lp.l1.buffers not in (1, 2):
            raise _plan_error(layer, f"buffers = {lp.l1.buffers}, expected 1 or 2")


def tile_rows(graph: IntGraph, layer: Layer, lp: LayerPlan) -> list[TileRow]:
    """The tile table. Slots: a tile whose input (or output channels) equal the previous
    tile's reuses the slot that holds them (the planner's DMA reuse rule); otherwise it loads
    into the other slot when double-buffered, so the prefetch never overwrites live data. The
    first tile of each row group (lp.row_groups: tensors in L3, network.c runs each group as
    its own tile loop from freshly staged rows) loads everything it uses."""
    group_starts = {g["tiles"][0] for g in lp.row_groups}
    out_info = graph.tensors[layer.output]
    in_shape = graph.tensors[layer.inputs[0]].shape
    rows: list[TileRow] = []
    prev: Tile | None = None
    in_slot = w_slot = lp.l1.buffers - 1  # so the first load goes to slot 0
    for i, t in enumerate(lp.tiles):
        _check_tile(layer, t, i, in_shape, out_info.shape)
        fresh = prev is None or i in group_starts
        load_in = int(fresh or (t.in_h, t.in_w, t.in_c) != (prev.in_h, prev.in_w, prev.in_c))
        if load_in:
            in_slot = (in_slot + 1) % lp.l1.buffers
        has_params = layer.op in PARAM_OPS
        load_params = int(has_params and (fresh or t.out_c != prev.out_c))
        if load_params:
            w_slot = (w_slot + 1) % lp.l1.buffers
        rows.append(_tile_row(layer, lp, t, i, in_shape, out_info,
                              (in_slot, load_in, w_slot if has_params else 0, load_params, i % lp.l1.buffers)))
        prev = t
    covered = sum(r.out_dims[0] * r.out_dims[1] * r.out_dims[2] for r in rows)
    expected = 4 if layer.op == "decode" else _volume(out_info.shape)
    if covered != expected:
        raise _plan_error(layer, f"tiles cover {covered} output elements, the output has {expected}")
    return rows


def _volume(shape: tuple[int, ...]) -> int:
    n = 1
    for s in shape:
        n *= s
    return n


def _check_tile(layer: Layer, t: Tile, i: int, in_shape, out_shape) -> None:
    bounds = {"in_h": (t.in_h, in_shape[0]), "in_w": (t.in_w, in_shape[1]), "in_c": (t.in_c, in_shape[2])}
    if layer.op != "decode":
        bounds.update({"out_h": (t.out_h, out_shape[0]), "out_w": (t.out_w, out_shape[1]),
                       "out_c": (t.out_c, out_shape[2])})
    for name, (r, n) in bounds.items():
        if not (0 <= r[0] < r[1] <= n):
            raise _plan_error(layer, f"tile {i} {name} {list(r)} outside 0..{n}")


def _tile_row(layer, lp, t: Tile, i, in_shape, out_info, slots) -> TileRow:
    in_dims = (t.in_h[1] - t.in_h[0], t.in_w[1] - t.in_w[0], t.in_c[1] - t.in_c[0])
    lands_padded = kernel_select.tile_lands_padded(layer, in_shape[2], t.pad)
    if lands_padded and (t.pad[1] or t.pad[3]):
        xin = landing_xfer(layer, i, in_shape, t, in_dims)
    else:
        xin = dma_safe(layer, box_xfer(in_shape, 1, t.in_h, t.in_w, t.in_c))
    if layer.op == "decode":  # one tile; the output is the int32[4] result
        out_dims = (1, 1, 4)
        xout = Xfer(0, 1, 0, 1, out_info.nbytes, 0)
        w_bytes, kl_bytes = int(layer.lut.size), 0
    else:
        out_dims = (t.out_h[1] - t.out_h[0], t.out_w[1] - t.out_w[0], t.out_c[1] - t.out_c[0])
        xout = dma_safe(layer, box_xfer(out_info.shape, 1, t.out_h, t.out_w, t.out_c))
        w_bytes, kl_bytes = params_bytes(layer, in_shape, out_dims[2])
    in_need = xin.nbytes * (2 if layer.op == "add" else 1)
    if lands_padded:  # the input with room for its padding
        in_need = (t.pad[0] + in_dims[0] + t.pad[2]) * (t.pad[1] + in_dims[1] + t.pad[3]) * in_dims[2]
    need = {"input": (in_need, lp.l1.in_bytes),
            "output": (xout.nbytes, lp.l1.out_bytes), "weights": (w_bytes, lp.l1.weight_bytes),
            "kappa/lambda": (kl_bytes, lp.l1.kappa_lambda_bytes)}
    for what, (n, have) in need.items():
        if n > have:
            raise _plan_error(layer, f"tile {i} needs {n} B of L1 {what}, the plan gives {have} B")
    if layer.op in WINDOW_OPS:  # the kernels' precondition: every window inside the padded tile
        (kh, kw), (sh, sw), (pt, pl, pb, pr) = layer.kernel, layer.stride, t.pad
        if (out_dims[0] - 1) * sh + kh > pt + in_dims[0] + pb or (out_dims[1] - 1) * sw + kw > pl + in_dims[1] + pr:
            raise _plan_error(layer, f"tile {i}: input {in_dims[0]}x{in_dims[1]} with pad {list(t.pad)} is smaller "
                                     f"than its {out_dims[0]}x{out_dims[1]} outputs' windows")
    if w_bytes > MAX_U16 or max(in_dims + out_dims) > MAX_U16 or max(t.pad) > MAX_U8:
        raise _plan_error(layer, f"tile {i} is too large for the C tile table (dims <= {MAX_U16}, pad <= {MAX_U8})")
    c0 = 0 if layer.op == "decode" else int(t.out_c[0])
    return TileRow(in_dims, out_dims, tuple(int(p) for p in t.pad), c0, *slots, xin, xout)


def landing_xfer(layer: Layer, i: int, in_shape, t: Tile, in_dims) -> Xfer:
    """The input rows of a tile with left or right padding of a layer that pads its input, as
    the tile loop's padded landing reads them (templates/c/d2d_exec.c land_side_padded): in_h rows of
    in_w pixels, one input row apart in L2, never merged (the loop reads each row with its
    neighbours' edge pixels, padded rows of (pl + in_w + pr) pixels, one 2D load)."""
    H, W, C = in_shape
    row, pitch = W * C, (t.pad[1] + in_dims[1] + t.pad[3]) * C
    if row > MAX_U16 or in_dims[0] * pitch > MAX_U16:
        raise _plan_error(layer, f"tile {i}: its padded input rows ({in_dims[0]} x {pitch} B, {row} B apart in L2) "
                                 f"exceed the GAP8 DMA limit {MAX_U16} B; re-plan with smaller tiles")
    return Xfer(((t.in_h[0] * W + t.in_w[0]) * C), 1, 0, in_dims[0], in_dims[1] * C, row)


def dma_safe(layer: Layer, x: Xfer) -> Xfer:
    """Respect the GAP8 cluster DMA limits (one copy <= 65535 B, 2D L2 stride <= 65535 B):
    rows further apart than that become one 1D copy each (the outer loop is ours)."""
    if x.n_outer == 1 and x.count > 1 and x.stride > MAX_U16:
        x = Xfer(x.l2_off, x.count, x.stride, 1, x.chunk, 0)
    if x.count > 1 and x.stride > MAX_U16:
        raise _plan_error(layer, f"DMA stride {x.stride} B exceeds the GAP8 limit {MAX_U16} B")
    if x.count * x.chunk > MAX_U16:
        raise _plan_error(layer, f"DMA copy of {x.count * x.chunk} B exceeds the GAP8 limit {MAX_U16} B")
    return x


def l1_layout(layer: Layer, lp: LayerPlan) -> L1Layout:
    """Slot buffers in the order kl, w, x0, x1, y (each 4-aligned), then the scratch."""
    u = lp.l1
    x_each = u.in_bytes // 2 if layer.op == "add" else u.in_bytes
    off = 0
    kl, w, x0, x1, y = [], [], [], [], []
    for _ in range(u.buffers):
        for lst, size in ((kl, u.kappa_lambda_bytes), (w, u.weight_bytes), (x0, x_each)):
            lst.append(off)
            off += align_l1(size)
        if layer.op == "add":
            x1.append(off)
            off += align_l1(x_each)
        else:
            x1.append(x0[-1])
        y.append(off)
        off += align_l1(u.out_bytes)
    scratch = off
    if scratch > MAX_U16:
        raise _plan_error(layer, f"L1 scratch offset {scratch} B is beyond the layer table's uint16 field")
    off += align_l1(u.scratch_bytes)
    return L1Layout(tuple(kl), tuple(w), tuple(x0), tuple(x1), tuple(y), scratch, off)


def layer_sources(graph: IntGraph, plan: NetworkPlan) -> list[LayerSource]:
    check_plan(graph, plan)
    out = []
    for i, (layer, lp, cid) in enumerate(zip(graph.layers, plan.layers, layer_ids(graph))):
        out.append(LayerSource(i, cid, layer, lp, tile_rows(graph, layer, lp), l1_layout(layer, lp),
                               weights_per_channel(layer.op, layer.kernel, tuple(graph.in_shape(layer)))))
    return out
