"""Analytic antialiasing of 2D primitives on a pixel grid, and window compositing.

Coverage uses a one-pixel box filter on the signed distance d to the shape's edge:
clip(0.5 - d / softness, 0, 1) (softness > 1 gives a blurred edge). Shapes thinner than a
pixel are capped at their width (2 x half-width), so a sub-pixel line or ellipse keeps its
true integrated area instead of showing up as a full-strength 1-px smear. Conic distance is
the first-order estimate f / |grad f|, exact on the edge.
"""
from __future__ import annotations

import numpy as np


def conic_coverage(coef: np.ndarray, us: np.ndarray, vs: np.ndarray, softness=1.0) -> np.ndarray:
    """[m, h, w] coverage of m ellipses given as [m, 7] (a, b, c, d, e, f, minor semi-axis px)."""
    a, b, c, d, e, f, minor = (coef[:, i, None, None].astype(np.float32) for i in range(7))
    u, v = us[None, None, :], vs[None, :, None]
    half_gu = (a * u + d) + b * v  # half the gradient
    half_gv = (b * u + e) + c * v
    value = u * half_gu
    value += v * half_gv
    value += (d * u + f) + e * v
    norm = np.multiply(half_gu, half_gu, out=half_gu)
    norm += half_gv * half_gv
    np.sqrt(norm, out=norm)
    norm *= 2.0 * np.float32(softness) if np.isscalar(softness) else 2.0 * softness
    norm += np.float32(1e-12)
    value /= norm  # signed distance / softness
    np.subtract(np.float32(0.5), value, out=value)
    np.minimum(value, np.minimum(2.0 * minor, 1.0), out=value)
    return np.maximum(value, 0.0, out=value)


def capsule_coverage(ends: np.ndarray, half_width: np.ndarray, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """[m, h, w] coverage of m thick segments: ends [m, 2, 2] (end, uv) px, half_width [m] px."""
    ax, ay = ends[:, 0, 0, None, None], ends[:, 0, 1, None, None]
    bx, by = ends[:, 1, 0, None, None] - ax, ends[:, 1, 1, None, None] - ay
    px, py = us[None, None, :] - ax, vs[None, :, None] - ay
    t = np.clip((px * bx + py * by) / (bx * bx + by * by + 1e-12), 0.0, 1.0)
    dx, dy = px - t * bx, py - t * by
    hw = half_width[:, None, None]
    dist = np.sqrt(dx * dx + dy * dy)
    return np.clip(np.minimum(hw + 0.5 - dist, np.minimum(2.0 * hw, 1.0)), 0.0, 1.0).astype(np.float32)


def gaussian_blob(centre: np.ndarray, sigma: np.ndarray, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """[m, h, w] exp(-r^2 / (2 sigma^2)) around centre [m, 2] px."""
    du = (us[None, None, :] - centre[:, 0, None, None]) ** 2
    dv = (vs[None, :, None] - centre[:, 1, None, None]) ** 2
    return np.exp(-(du + dv) / (2.0 * sigma[:, None, None] ** 2)).astype(np.float32)


def union(coverages) -> np.ndarray:
    """Coverage of the union of overlapping parts of one opaque object: 1 - prod(1 - c)."""
    clear = None
    for c in coverages:
        clear = 1.0 - c if clear is None else clear * (1.0 - c)
    return 1.0 - clear


class WindowCanvas:
    """A chunk of frames painted in place through square windows.

    A window is kept inside the image (its corner clamped), so a shape near the border is
    drawn off-centre in its window; every part of it that is on the image still lies in
    the window as long as the window is at least as large as the shape's extent.
    `window(frames, u0, v0, size)` gathers the [m, size, size] patches whose top-left pixel
    is image column u0, row v0; `put` writes them back.
    """

    def __init__(self, frames: np.ndarray):
        self.data = frames
        _, self.h, self.w = frames.shape

    def clamp_corner(self, u0: np.ndarray, v0: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        return (np.clip(u0, 0, self.w - size).astype(np.int64), np.clip(v0, 0, self.h - size).astype(np.int64))

    def _index(self, frames, u0, v0, size):
        span = np.arange(size)
        return frames[:, None, None], v0[:, None, None] + span[None, :, None], u0[:, None, None] + span[None, None, :]

    def window(self, frames, u0, v0, size) -> np.ndarray:
        return self.data[self._index(frames, u0, v0, size)]

    def put(self, frames, u0, v0, size, patch) -> None:
        self.data[self._index(frames, u0, v0, size)] = patch


def ellipse_conic(centre: np.ndarray, axes: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """[m, 7] conic rows (as conic_coverage takes them) of 2D ellipses: centre [m, 2], semi-axes [m, 2] px."""
    c, s = np.cos(angle), np.sin(angle)
    ia, ib = 1 / axes[:, 0] ** 2, 1 / axes[:, 1] ** 2
    qa, qb, qc = c * c * ia + s * s * ib, c * s * (ia - ib), s * s * ia + c * c * ib
    mu, mv = centre[:, 0], centre[:, 1]
    d, e = -(qa * mu + qb * mv), -(qb * mu + qc * mv)
    f = qa * mu * mu + 2 * qb * mu * mv + qc * mv * mv - 1
    scale = np.maximum(np.abs(qa), np.abs(qc))
    rows = np.stack([qa, qb, qc, d, e, f], axis=1) / scale[:, None]
    return np.concatenate([rows, axes.min(axis=1, keepdims=True)], axis=1)
