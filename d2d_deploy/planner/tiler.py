"""L1 tile geometry: output tiles -> input tiles with halo and per-edge padding, and their traffic.

A layer's output (H_out, W_out, C_out) is cut into a cartesian product of per-axis ranges of
one tile size (the last range of an axis is shorter). Each output range maps to the input
range its windows read, clipped to the tensor, plus the zero rows/columns outside it (`pad`).
Standard conv and linear read all input channels; depthwise/pool/add read the tile's channels.
Linear and decode read the whole input (decode: one tile; its int32[4] output counts as 1x1x4).

Because tiles are a cartesian product, per-axis statistics (tile count, largest and summed
input extent) give exact L1 maxima and DMA totals of a whole tiling without listing its tiles;
the search in plan.py evaluates thousands of candidate tile shapes that way (numpy arrays).

DMA reuse rule (what `traffic` counts and codegen may rely on): a tile loads its input only if
its input ranges differ from the previous tile's, and its weights + kappa/lambda only if its
out_c range differs from the previous tile's; every tile stores its output.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from d2d_deploy import kernel_select
from d2d_deploy.errors import UnsupportedError
from d2d_deploy.ir import (KAPPA_LAMBDA_BYTES_PER_CHANNEL, KAPPA_LAMBDA_OPS, OPS, WINDOW_OPS, IntGraph, Layer,
                           conv_out_size, weights_per_channel)
from d2d_deploy.planner.types import Range, Tile

CHANNELWISE_OPS = ("dwconv", "avgpool", "maxpool", "add")  # input channels = the tile's channels
WHOLE_INPUT_OPS = ("linear", "decode")
# Kernel policy: tile-size multiples tried per axis and preferred on equal estimated cost
# (H_out rows over 8 cores, even W_out, 4-channel register blocks).
AXIS_MULTIPLE = (8, 2, 4)
ORDERS = ("hwc", "chw")  # hwc: channel tiles innermost; chw: channel tiles outermost


@dataclass(frozen=True)
class LayerGeometry:
    """What tiling needs to know about a layer: shapes (HWC), window, bytes per element."""

    name: str
    op: str
    in_shape: tuple[int, int, int]
    out_shape: tuple[int, int, int]  # decode: (1, 1, 4)
    kernel: tuple[int, int]
    stride: tuple[int, int]
    pad: tuple[int, int, int, int]  # top, left, bottom, right
    n_inputs: int  # 2 for add
    out_elem_bytes: int  # 4 for decode's int32, else 1
    lut_bytes: int  # decode's sigmoid tables

    @property
    def weight_bytes_per_channel(self) -> int:
        return weights_per_channel(self.op, self.kernel, self.in_shape)

    @property
    def kappa_lambda_bytes_per_channel(self) -> int:
        return KAPPA_LAMBDA_BYTES_PER_CHANNEL if self.op in KAPPA_LAMBDA_OPS else 0

    @property
    def pads_input(self) -> bool:
        """A padded tile's input lands in L1 in its padded layout (kernel_select.pads_input)."""
        return kernel_select.pads_input(self.op, self.kernel, self.in_shape[2], self.pad)

    @property
    def macs_per_output(self) -> int:
        return weights_per_channel(self.op, self.kernel, self.in_shape)

    def window(self, th, tw):
        """Input rows and columns the windows of a th x tw output tile span, padding included
        (elementwise over numpy arrays)."""
        return (th - 1) * self.stride[0] + self.kernel[0], (tw - 1) * self.stride[1] + self.kernel[1]


def layer_geometry(graph: IntGraph, layer: Layer) -> LayerGeometry:
    """Extract and check a layer's geometry; an inconsistent or unknown layer is an error."""
    if layer.op not in OPS:
        raise UnsupportedError(f"layer '{layer.name}': op '{layer.op}' is not one of {', '.join(OPS)}")
    in_shape = tuple(graph.in_shape(layer))
    out_shape = tuple(graph.out_shape(layer))
    if len(in_shape) != 3:
        raise UnsupportedError(f"layer '{layer.name}': input shape {in_shape} is not HWC")
    kernel, stride, pad = layer.kernel, layer.stride, layer.pad
    if layer.op == "decode":
        out_shape = (1, 1, int(np.prod(out_shape)))
    elif layer.op == "linear":
        kernel, stride, pad = (1, 1), (1, 1), (0, 0, 0, 0)
        if out_shape[:2] != (1, 1):
            raise UnsupportedError(f"layer '{layer.name}': linear output {out_shape} is not 1x1xC")
    else:
        if layer.op == "add":
            kernel, stride, pad = (1, 1), (1, 1), (0, 0, 0, 0)
            if len(layer.inputs) != 2 or tuple(graph.in_shape(layer, 1)) != in_shape:
                raise UnsupportedError(f"layer '{layer.name}': add needs two inputs of shape {in_shape}")
        expect = (conv_out_size(in_shape[0], kernel[0], stride[0], pad[0], pad[2]),
                  conv_out_size(in_shape[1], kernel[1], stride[1], pad[1], pad[3]))
        if tuple(out_shape[:2]) != expect:
            raise UnsupportedError(f"layer '{layer.name}': output {out_shape[0]}x{out_shape[1]} does not match "
                                   f"kernel/stride/pad ({expect[0]}x{expect[1]})")
        if layer.op in CHANNELWISE_OPS and out_shape[2] != in_shape[2]:
            raise UnsupportedError(f"layer '{layer.name}': {layer.op} changes channels {in_shape[2]} -> {out_shape[2]}")
    out_bytes = 4 if graph.tensor(layer.output).dtype == "int32" else 1
    lut_bytes = int(layer.lut.size) if layer.lut is not None else (3 * 256 if layer.op == "decode" else 0)
    return LayerGeometry(layer.name, layer.op, in_shape, tuple(int(s) for s in out_shape), tuple(kernel),
                         tuple(stride), tuple(pad), 2 if layer.op == "add" else 1, out_bytes, lut_bytes)


def split_axis(n: int, t: int) -> list[Range]:
    """[0, n) cut into ranges of length t (the last one shorter)."""
    return [(start, min(start + t, n)) for start in range(0, n, t)]


def input_span(out_range: Range, kernel: int, stride: int, pad_lo: int, n_in: int) -> tuple[Range, tuple[int, int]]:
    """Input range the windows of out_range read, clipped to [0, n_in), and the zeros cut off."""
    start = out_range[0] * stride - pad_lo
    stop = (out_range[1] - 1) * stride - pad_lo + kernel
    lo, hi = max(0, start), min(n_in, stop)
    return (lo, hi), (lo - start, stop - hi)


def _axis_spans(geom: LayerGeometry, axis: int, ranges: list[Range]) -> list[tuple[Range, tuple[int, int]]]:
    n_in = geom.in_shape[axis]
    if geom.op in WHOLE_INPUT_OPS:
        return [((0, n_in), (0, 0)) for _ in ranges]
    return [input_span(r, geom.kernel[axis], geom.stride[axis], geom.pad[axis], n_in) for r in ranges]


def make_tiles(geom: LayerGeometry, tile_shape: tuple[int, int, int], order: str = "hwc") -> list[Tile]:
    """All tiles of a tiling, in execution order (hwc: channel tiles innermost)."""
    th, tw, tc = tile_shape
    h_out, w_out, c_out = geom.out_shape
    rows = list(zip(split_axis(h_out, th), _axis_spans(geom, 0, split_axis(h_out, th))))
    cols = list(zip(split_axis(w_out, tw), _axis_spans(geom, 1, split_axis(w_out, tw))))
    chans = split_axis(c_out, tc)
    in_c_all = (0, geom.in_shape[2])

    def tile(row, col, oc: Range) -> Tile:
        (oh, ((ih, (pt, pb)))), (ow, ((iw, (pl, pr)))) = row, col
        in_c = oc if geom.op in CHANNELWISE_OPS else in_c_all
        return Tile(oh, ow, oc, ih, iw, in_c, (pt, pl, pb, pr))

    if order == "hwc":
        return [tile(r, c, oc) for r in rows for c in cols for oc in chans]
    if order == "chw":
        return [tile(r, c, oc) for oc in chans for r in rows for c in cols]
    raise ValueError(f"unknown tile order '{order}'")


def candidate_sizes(n: int, multiple: int) -> np.ndarray:
    """Tile sizes worth trying along an axis of length n: every size that gives a distinct tile
    count (ceil(n/k)), the multiples of `multiple`, and n itself."""
    sizes = {math.ceil(n / k) for k in range(1, n + 1)} | set(range(multiple, n + 1, multiple)) | {n}
    return np.array(sorted(sizes), dtype=np.int64)


@dataclass
class AxisOptions:
    """Per-axis statistics of each candidate tile size (numpy arrays, one entry per size)."""

    size: np.ndarray  # tile size t
    n_tiles: np.ndarray
    n_full: np.ndarray  # tiles of size t
    rem: np.ndarray  # size of the last, shorter tile (0 if none)
    in_max: np.ndarray  # largest input extent of a tile
    in_sum: np.ndarray  # input extents summed over the axis' tiles
    in_whole: np.ndarray  # bool: one tile whose input is the whole axis of the input tensor


def axis_options(geom: LayerGeometry, axis: int, sizes: np.ndarray) -> AxisOptions:
    n_out = geom.out_shape[axis]
    n_in = geom.in_shape[axis] if axis < 2 or geom.op in CHANNELWISE_OPS else None
    in_max, in_sum, in_whole = [], [], []
    for t in sizes:
        ranges = split_axis(n_out, int(t))
        if axis == 2:  # channels: conv/linear/decode read all input channels whatever the tile
            extents = [b - a for a, b in ranges] if geom.op in CHANNELWISE_OPS else [geom.in_shape[2]] * len(ranges)
            whole = len(ranges) == 1 and n_in is not None
        else:
            spans = _axis_spans(geom, axis, ranges)
            extents = [hi - lo for (lo, hi), _ in spans]
            whole = len(ranges) == 1 and extents[0] == n_in
        in_max.append(max(extents))
        in_sum.append(sum(extents))
        in_whole.append(whole)
    n_tiles = -(-n_out // sizes)
    return AxisOptions(sizes, n_tiles, n_out // sizes, n_out % sizes, np.array(in_max), np.array(in_sum),
                       np.array(in_whole, dtype=bool))


def search_axes(geom: LayerGeometry) -> tuple[AxisOptions, AxisOptions, AxisOptions]:
    """Candidate sizes per axis: linear tiles C_out only, decode is one tile."""
    h_out, w_out, c_out = geom.out_shape
    if geom.op == "decode":
        sizes = [np.array([h_out]), np.array([w_out]), np.array([c_out])]
    elif geom.op == "linear":
        sizes = [np.array([h_out]), np.array([w_out]), candidate_sizes(c_out, AXIS_MULTIPLE[2])]
    else:
        sizes = [candidate_sizes(n, m) for n, m in zip(geom.out_shape, AXIS_MULTIPLE)]
    return tuple(axis_options(geom, axis, np.asarray(s, dtype=np.int64)) for axis, s in enumerate(sizes))


def traffic(geom: LayerGeometry, h: AxisOptions, w: AxisOptions, c: AxisOptions, order: str) -> dict[str, np.ndarray]:
    """Exact L2<->L1 traffic of tilings under the reuse rule (module docstring), elementwise over
    broadcastable AxisOptions: bytes, transfers (DMA commands) and bursts (contiguous chunks)."""
    n_s = h.n_tiles * w.n_tiles
    n_c = c.n_tiles
    n_tiles = n_s * n_c
    # Input: conv/linear/decode tiles read all channels, so consecutive tiles that differ only in
    # out_c share the input; depthwise/pool/add tiles all have their own input.
    if geom.op in CHANNELWISE_OPS:
        in_loads = n_tiles
        in_bytes = h.in_sum * w.in_sum * c.in_sum * geom.n_inputs
    else:
        repeats = np.where((n_s > 1) & (order == "chw"), n_c, 1)
        in_loads = n_s * repeats
        in_bytes = h.in_sum * w.in_sum * geom.in_shape[2] * repeats
    # Contiguous chunks of one HWC input tile: 1 if it spans whole rows of all channels, else one
    # per row, or one per pixel when channels are cut.
    if geom.op in CHANNELWISE_OPS:
        in_bursts = np.where(n_c > 1, h.in_sum * w.in_sum * n_c,
                             np.where(w.in_whole, h.n_tiles, h.in_sum * w.n_tiles)) * geom.n_inputs
    else:
        in_bursts = np.where(w.in_whole, in_loads, h.in_sum * w.n_tiles * (in_loads // n_s))
    per_channel = geom.weight_bytes_per_channel + geom.kappa_lambda_bytes_per_channel
    w_arrays = (geom.weight_bytes_per_channel > 0) + 2 * (geom.kappa_lambda_bytes_per_channel > 0) + (geom.lut_bytes > 0)
    w_repeats = np.where((n_c > 1) & (order == "hwc"), n_s, 1)
    w_bytes = (geom.out_shape[2] * per_channel + geom.lut_bytes) * w_repeats
    w_loads = np.where(n_c > 1, n_c * w_repeats, 1) * (w_arrays > 0)
    h_out, w_out, c_out = geom.out_shape
    out_bytes = np.full(np.shape(n_tiles), h_out * w_out * c_out * geom.out_elem_bytes)
    out_bursts = np.where(n_c > 1, h_out * w_out * n_c, np.where(w.n_tiles > 1, h_out * w.n_tiles, h.n_tiles))
    return {"bytes": in_bytes + w_bytes + out_bytes, "in_bytes": in_bytes, "weight_bytes": w_bytes,
            "out_bytes": out_bytes, "transfers": in_loads * geom.n_inputs + w_loads * w_arrays + n_tiles,
            "bursts": in_bursts + out_bursts + w_loads * w_arrays, "n_tiles": n_tiles}
