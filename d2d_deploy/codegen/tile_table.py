"""The compact C tile table of a layer: each distinct tile shape once, then 12 B per tile.

The tile grid is regular: the interior tiles of a layer share their kernel geometry and the
shape of their DMA copies, and only the edge tiles (last row/column/channel block, padded
borders) differ. Per tile only the L2 offsets of its two copies, its first output channel and
its slot flags vary. So a layer's table (templates/c/d2d_exec.h) is
  shapes[]  d2d_tile_shape_t {geom, xin, xout}: the kernel geometry and the two DMA copies
            without their L2 offset, SHAPE_BYTES each, one per distinct shape (a plain grid
            has at most 3 x 3 x 2: first/inner/last in H and W, inner/last in C);
  tiles[]   d2d_tile_t {xin_off, xout_off, c0, shape_flags}, TILE_BYTES each, with
            shape_flags = shape index | in_slot << 12 | load_in << 13 | w_slot << 14 |
            load_params << 15. The output slot is the tile index modulo the layer's buffers.
The table is derived from the TileRows of layer_sources.py (which stay the checked,
expanded form); the byte sizes here are what the L2 plan counts for the tables.
"""
from __future__ import annotations

from dataclasses import dataclass

from d2d_deploy.errors import D2DError

TILE_BYTES = 12  # sizeof(d2d_tile_t): 2 x uint32 + 2 x uint16
SHAPE_BYTES = 60  # sizeof(d2d_tile_shape_t): geom 20 (6 x uint16 + 8 x uint8) + 2 x 5 x uint32
LAYER_BYTES = 144  # sizeof(d2d_layer_t) on a 32-bit target (ilp32): pointers, L1 layout, constants
SHAPE_BITS = 12
MAX_SHAPES = 1 << SHAPE_BITS


@dataclass(frozen=True)
class TileShape:
    """What tiles of one shape share: kernel geometry (in/out dims, pad) and the copies' shapes."""

    in_dims: tuple[int, int, int]
    out_dims: tuple[int, int, int]
    pad: tuple[int, int, int, int]
    xin: tuple[int, int, int, int, int]  # n_outer, outer_stride, count, chunk, stride
    xout: tuple[int, int, int, int, int]


@dataclass(frozen=True)
class TileEntry:
    xin_off: int
    xout_off: int
    c0: int
    shape_flags: int


def _copy_shape(x) -> tuple[int, int, int, int, int]:
    return (x.n_outer, x.outer_stride, x.count, x.chunk, x.stride)


def compact(layer_name: str, rows, buffers: int) -> tuple[list[TileShape], list[TileEntry]]:
    """(distinct shapes in first-use order, one entry per tile) of a layer's TileRows."""
    index: dict[TileShape, int] = {}
    entries = []
    for i, row in enumerate(rows):
        if row.out_slot != i % buffers:  # the C derives the output slot; the rows must agree
            raise D2DError(f"plan: layer '{layer_name}': tile {i} writes output slot {row.out_slot}, the C tile "
                           f"loop uses {i % buffers}")
        shape = TileShape(row.in_dims, row.out_dims, row.pad, _copy_shape(row.xin), _copy_shape(row.xout))
        k = index.setdefault(shape, len(index))
        flags = row.in_slot | row.load_in << 1 | row.w_slot << 2 | row.load_params << 3
        entries.append(TileEntry(row.xin.l2_off, row.xout.l2_off, row.c0, k | flags << SHAPE_BITS))
    if len(index) > MAX_SHAPES:
        raise D2DError(f"plan: layer '{layer_name}' has {len(index)} distinct tile shapes, the C tile table holds "
                       f"{MAX_SHAPES}; re-plan with another L1 budget")
    return list(index), entries


def count_shapes(tiles) -> int:
    """Distinct shapes of a layer's planned Tiles, as `compact` will find them: a copy's shape
    follows from the tile's dims within the fixed tensor shape (layer_sources.box_xfer)."""
    return len({(t.in_h[1] - t.in_h[0], t.in_w[1] - t.in_w[0], t.in_c[1] - t.in_c[0], t.out_h[1] - t.out_h[0],
                 t.out_w[1] - t.out_w[0], t.out_c[1] - t.out_c[0], tuple(t.pad)) for t in tiles})


def table_bytes(n_shapes: int, n_tiles: int) -> int:
    """Bytes of one layer's tables in the program image: shapes, tiles and the layer descriptor."""
    return n_shapes * SHAPE_BYTES + n_tiles * TILE_BYTES + LAYER_BYTES
