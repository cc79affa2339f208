"""L1 bytes of a tiling: the one formula the planner's search, its checks and codegen's buffers use.

  L1 = buffers * (in + out + weights + kappa_lambda) + scratch
each term the largest over the layer's tiles (per axis the largest extent: tiles are a cartesian
product) rounded up to a multiple of L1_ALIGN bytes (every L1 buffer is word-aligned, so these
are the bytes the generated C really places; add: each of its two inputs rounded), buffers = 2
when double-buffered and the layer has more than one tile (a single tile has nothing to
prefetch), else 1; scratch from d2d_deploy.kernel_select (kernel work memory), rounded likewise.
`l1_terms` works elementwise on numpy arrays so the search can size thousands of candidates.
"""
from __future__ import annotations

import numpy as np

from d2d_deploy import kernel_select
from d2d_deploy.ir import IntGraph, Layer
from d2d_deploy.planner.tiler import CHANNELWISE_OPS, LayerGeometry, axis_options, layer_geometry
from d2d_deploy.planner.types import L1Usage


def tile_in_channels(geom: LayerGeometry, tc):
    """Input channels a tile reads: all for conv/linear/decode, the tile's own otherwise."""
    return tc if geom.op in CHANNELWISE_OPS else geom.in_shape[2]


L1_ALIGN = 4  # bytes; int32 kappa/lambda and word loads of the kernels need it


def align_l1(n):
    """n (an int or a numpy array) rounded up to a multiple of L1_ALIGN."""
    return -(-n // L1_ALIGN) * L1_ALIGN


def l1_terms(geom: LayerGeometry, in_h, in_w, th, tw, tc) -> dict:
    """Per-buffer bytes (aligned) for tiles of output th x tw x tc reading in_h x in_w input pixels
    (a layer that pads its input: its padded window, kernel_select.pads_input)."""
    if geom.pads_input:
        in_h, in_w = geom.window(th, tw)
    in_bytes = align_l1(in_h * in_w * tile_in_channels(geom, tc)) * geom.n_inputs
    out_bytes = align_l1(th * tw * tc * geom.out_elem_bytes)
    weight_bytes = align_l1(tc * geom.weight_bytes_per_channel + geom.lut_bytes)
    kappa_lambda_bytes = tc * geom.kappa_lambda_bytes_per_channel
    return {"in_bytes": in_bytes, "out_bytes": out_bytes, "weight_bytes": weight_bytes,
            "kappa_lambda_bytes": kappa_lambda_bytes}


def buffer_count(n_tiles, double_buffer: bool):
    return np.where((n_tiles > 1) & double_buffer, 2, 1)


def scratch(geom: LayerGeometry, n_cores: int) -> int:
    """Kernel scratch of the layer's kernel call (kernel_select.py owns the formula)."""
    return align_l1(kernel_select.scratch_bytes(geom.op, n_cores))


def l1_usage(graph: IntGraph, layer: Layer, tile_shape: tuple[int, int, int], target: dict) -> L1Usage:
    """L1 bytes of `layer` tiled with full tiles of `tile_shape` (th, tw, tc) on `target`."""
    geom = layer_geometry(graph, layer)
    if not all(1 <= t <= n for t, n in zip(tile_shape, geom.out_shape)):
        raise ValueError(f"layer '{layer.name}': tile {tile_shape} outside output {geom.out_shape}")
    h, w, c = (axis_options(geom, axis, np.array([size])) for axis, size in enumerate(tile_shape))
    terms = l1_terms(geom, h.in_max[0], w.in_max[0], *tile_shape)
    n_tiles = int(h.n_tiles[0] * w.n_tiles[0] * c.n_tiles[0])
    return L1Usage(**{k: int(v) for k, v in terms.items()},
                   scratch_bytes=scratch(geom, target["cores"]),
                   buffers=int(buffer_count(n_tiles, target["double_buffer"])))
