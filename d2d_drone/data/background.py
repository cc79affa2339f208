"""Procedural indoor backgrounds (scene radiance, ~0..1.6), vectorized over a chunk of frames.

A frame is: a wall lit unevenly (separable gradient, a vertical room corner where the
brightness jumps), a floor or ceiling beyond a horizontal horizon, 1 to RECTS
axis-aligned rectangles (furniture, doors, pictures, bright windows, thin shelf edges and
frames) stacked in random depth order, an oblique line (a cable or an edge) in half of the
frames, and a multi-scale texture (value noise on 5..40-cell grids, bilinear) whose
amplitude differs per surface. Each pixel's surface comes from bit masks: bits 0-7 say
which rectangles cover its column and row (ANDed), bit 8 floor/ceiling, bits 9+ the frame
in the chunk; a per-frame table maps the mask to the front surface's brightness and
texture amplitude, so the cost does not grow with the number of rectangles. Rectangle
edges are pixel-sharp (the optics blur of sensor.py softens them).
"""
from __future__ import annotations

import numpy as np

RECTS = 8  # rectangles per frame at most: mask bits 0..7
_FLOOR_BIT = 1 << RECTS
_TABLE = 1 << (RECTS + 1)  # table entries per frame
# surface of each (RECTS + 1)-bit mask: 2 + the front (highest) rectangle; else 1 floor; else 0 wall
_low = np.arange(_TABLE) & (_FLOOR_BIT - 1)
_front = np.where(_low > 0, np.floor(np.log2(np.maximum(_low, 1))).astype(np.int64), -1)
SURFACE_OF_MASK = np.where(_front >= 0, 2 + _front, (np.arange(_TABLE) >> RECTS) & 1)
NOISE_GRIDS = (5, 10, 20, 40)


def _bilinear_matrix(n_out: int, n_in: int) -> np.ndarray:
    """[n_out, n_in] bilinear interpolation from a coarse grid spanning the same extent (edges clamped)."""
    pos = np.clip((np.arange(n_out) + 0.5) * n_in / n_out - 0.5, 0, n_in - 1)
    lo = np.minimum(np.floor(pos).astype(int), n_in - 2) if n_in > 1 else np.zeros(n_out, dtype=int)
    frac = pos - lo
    m = np.zeros((n_out, n_in))
    m[np.arange(n_out), lo] += 1 - frac
    m[np.arange(n_out), np.minimum(lo + 1, n_in - 1)] += frac
    return m.astype(np.float32)


def multiscale_noise(rng: np.random.Generator, n: int, height: int, width: int) -> np.ndarray:
    """[n, height, width] zero-mean value noise of std ~1, energy spread over NOISE_GRIDS scales."""
    fine = NOISE_GRIDS[-1]
    field = np.zeros((n, fine, fine), dtype=np.float32)
    weights = rng.dirichlet(np.ones(len(NOISE_GRIDS)), n).astype(np.float32)  # per-frame spectrum
    for grid, w in zip(NOISE_GRIDS, weights.T):
        coarse = rng.standard_normal((n, grid, grid), dtype=np.float32) * np.sqrt(w)[:, None, None]
        up = _bilinear_matrix(fine, grid)
        field += up @ coarse @ up.T
    wide = (field.reshape(n * fine, fine) @ _bilinear_matrix(width, fine).T).reshape(n, fine, width)
    return np.matmul(_bilinear_matrix(height, fine), wide) * 1.6  # 1.6: bilinear smoothing loses variance


def render_backgrounds(rng: np.random.Generator, n: int, height: int, width: int) -> np.ndarray:
    """[n, height, width] float32 scene radiance of n random rooms."""
    cu, cv = np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32)
    size = float(max(height, width))  # scale of the random lengths below
    wall = rng.uniform(0.2, 0.85, n)
    grad_u, grad_v = rng.uniform(-0.35, 0.35, (2, n))
    corner_u = rng.uniform(-width, 2 * width, n)  # a corner inside the frame a third of the time
    corner_gain = rng.uniform(0.65, 1.35, n)
    col_gain = (1 + grad_u[:, None] * (cu - width / 2) / (width / 2)) * np.where(
        cu[None, :] > corner_u[:, None], corner_gain[:, None], 1.0)
    row_gain = wall[:, None] * (1 + grad_v[:, None] * (cv - height / 2) / (height / 2))
    lighting = row_gain.astype(np.float32)[:, :, None] * col_gain.astype(np.float32)[:, None, :]

    horizon = rng.uniform(-0.3 * height, 1.3 * height, n)
    floor_below = rng.random(n) < 0.75  # else a ceiling above the horizon
    beyond_v = np.where(floor_below[:, None], cv[None, :] > horizon[:, None], cv[None, :] < horizon[:, None])

    count = rng.integers(1, RECTS + 1, n)
    exists = np.arange(RECTS)[None, :] < count[:, None]
    thin = rng.random((n, RECTS)) < 0.2  # shelf edges, door frames, table legs
    horizontal = rng.random((n, RECTS)) < 0.5
    extent = np.exp(rng.uniform(np.log(6), np.log(0.8 * size), (2, n, RECTS)))
    thin_size = rng.uniform(1.0, 4.0, (n, RECTS))
    rect_w = np.where(thin & ~horizontal, thin_size, extent[0])
    rect_h = np.where(thin & horizontal, thin_size, extent[1])
    mid_u = rng.uniform(-0.1 * width, 1.1 * width, (n, RECTS))
    mid_v = rng.uniform(-0.1 * height, 1.1 * height, (n, RECTS))
    shade = rng.uniform(0.05, 1.1, (n, RECTS)) * np.where(rng.random((n, RECTS)) < 0.08, 1.6, 1.0)  # windows
    floor_gain = rng.uniform(0.45, 1.5, n)
    amplitude = rng.uniform(0.0, 0.2, (n, RECTS + 2)) ** 1.5 * 1.5  # texture per surface, std up to 13%

    bits = (1 << np.arange(RECTS, dtype=np.int64))[None, :, None]
    in_u = (np.abs(cu[None, None, :] - mid_u[..., None]) < rect_w[..., None] / 2) & exists[..., None]
    in_v = (np.abs(cv[None, None, :] - mid_v[..., None]) < rect_h[..., None] / 2) & exists[..., None]
    mask_u = (in_u * bits).sum(axis=1) | ~(_FLOOR_BIT - 1)  # all high bits set: the row's pass through
    mask_v = (in_v * bits).sum(axis=1) | beyond_v * _FLOOR_BIT | (np.arange(n)[:, None] * _TABLE)
    index = mask_v[:, :, None] & mask_u[:, None, :]  # [n, height, width] int64 (intp: fast take)

    palette = np.concatenate([np.ones((n, 1)), floor_gain[:, None], shade / wall[:, None]], axis=1)
    brightness = np.take(palette[:, SURFACE_OF_MASK].astype(np.float32).reshape(-1), index, mode="clip")
    texture = np.take(amplitude[:, SURFACE_OF_MASK].astype(np.float32).reshape(-1), index, mode="clip")
    texture *= multiscale_noise(rng, n, height, width)
    texture += 1.0
    scene = lighting
    scene *= brightness
    scene *= texture

    lined = np.flatnonzero(rng.random(n) < 0.5)  # an oblique line: cable or edge
    angle = rng.uniform(0, np.pi, lined.size)
    offset = rng.uniform(-size / 2, size / 2, lined.size)  # signed distance from the image centre
    half_width = rng.uniform(0.3, 1.5, lined.size)
    contrast = rng.uniform(-0.35, 0.35, lined.size).astype(np.float32)
    dist = np.abs((np.cos(angle)[:, None, None] * (cu - width / 2)[None, None, :] - offset[:, None, None]).astype(
        np.float32) + (np.sin(angle)[:, None, None] * (cv - height / 2)[None, :, None]).astype(np.float32))
    cover = np.clip((half_width + 0.5)[:, None, None].astype(np.float32) - dist, 0.0,
                    np.minimum(2 * half_width, 1.0)[:, None, None].astype(np.float32))
    scene[lined] += contrast[:, None, None] * cover
    return np.maximum(scene, 0.0, out=scene)
