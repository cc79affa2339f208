"""The camera's imaging chain on scene radiance: blur, vignetting, exposure, noise, tone, 8 bits.

Optics blur is a Gaussian PSF (sigma 0.3-1.05 px); 15% of frames add motion blur, a box
of 2-8 px along the image rows (yaw) or columns (climb); both are separable and applied as
one 160x160 matrix per axis, shared by all frames of a (sigma, length) level. Vignetting
is 1 - k r^2 (k 0.05-0.5, r = 1 at the corners). Exposure is a log-normal gain (sigma
0.35) plus black level. Noise is shot noise (variance signal / photons, photons
300-3000 per full-scale unit) plus read noise (0.3-1.5% of full scale) and a per-row offset
(HM01B0-like banding); the per-pixel noise is near-Gaussian (irwin_hall_noise). The tone curve (gamma 0.8-1.25) and 8-bit rounding go
through a 4096-entry table per frame.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

BLUR_SIGMAS = (0.3, 0.45, 0.6, 0.75, 0.9, 1.05)  # px
MOTION_LENGTHS = (2, 3, 4, 6, 8)  # px
TONE_LEVELS = 4096


@lru_cache(maxsize=None)
def blur_matrix(size: int, sigma: float, length: int) -> np.ndarray:
    """[size, size] row-stochastic blur: Gaussian(sigma) convolved with a box of `length` px.

    Rows near the border are renormalized (the image is not extended), so a flat image stays flat."""
    radius = int(np.ceil(3 * sigma + length / 2)) + 1
    taps = np.arange(-radius, radius + 1, dtype=np.float64)
    gauss = np.exp(-0.5 * (taps / sigma) ** 2)
    box = np.clip(length / 2 + 0.5 - np.abs(taps), 0, 1)  # an even length gets half-weight end taps
    kernel = np.convolve(gauss, box, mode="same")
    offset = np.arange(size)[None, :] - np.arange(size)[:, None]
    m = np.where(np.abs(offset) <= radius, kernel[np.clip(offset + radius, 0, 2 * radius)], 0.0)
    return (m / m.sum(axis=1, keepdims=True)).astype(np.float32)


def irwin_hall_noise(rng: np.random.Generator, shape) -> np.ndarray:
    """int16 zero-mean noise a + b - c - d of four uniform random bytes (std IRWIN_HALL_STD).

    Irwin-Hall with n = 4: a smooth symmetric bell (excess kurtosis -0.3, support +-3.5
    sigma) from the generator's raw bits, seven times cheaper than rng.standard_normal, which
    dominated the renderer's time."""
    count = int(np.prod(shape))
    raw = rng.bit_generator.random_raw((count + 1) // 2).view(np.uint8)[:4 * count].reshape(4, count)
    total = raw[0].astype(np.int16)
    total += raw[1]
    total -= raw[2]
    total -= raw[3]
    return total.reshape(shape)


IRWIN_HALL_STD = float(np.sqrt(4 * (256 ** 2 - 1) / 12))


def _blur(img: np.ndarray, sigma_level: np.ndarray, len_u: np.ndarray, len_v: np.ndarray) -> np.ndarray:
    """Separable blur of each frame; frames must come sorted so that equal settings are contiguous."""
    n, h, w = img.shape
    out = np.empty_like(img)
    key = (sigma_level * 16 + len_u) * 16 + len_v
    edges = np.flatnonzero(np.diff(key)) + 1
    for a, b in zip(np.r_[0, edges], np.r_[edges, n]):
        sigma = BLUR_SIGMAS[sigma_level[a]]
        across = (img[a:b].reshape(-1, w) @ blur_matrix(w, sigma, int(len_u[a])).T).reshape(b - a, h, w)
        np.matmul(blur_matrix(h, sigma, int(len_v[a])), across, out=out[a:b])
    return out


def apply_camera(rng: np.random.Generator, scene: np.ndarray) -> np.ndarray:
    """[n, h, w] float32 scene radiance -> uint8 frames as the HM01B0 would deliver them.

    n <= 1024: the frames' tone-table offsets are carried in float32, exact below 2^22."""
    n, h, w = scene.shape
    if n * TONE_LEVELS > 2 ** 22:
        raise ValueError(f"apply_camera takes at most {2 ** 22 // TONE_LEVELS} frames per call, got {n}")
    sigma_level = rng.integers(0, len(BLUR_SIGMAS), n)
    moving = rng.random(n) < 0.15
    along_rows = rng.random(n) < 0.6
    length = np.where(moving, np.asarray(MOTION_LENGTHS)[rng.integers(0, len(MOTION_LENGTHS), n)], 1)
    len_u, len_v = np.where(along_rows, length, 1), np.where(along_rows, 1, length)
    vignette = rng.uniform(0.05, 0.5, n)
    gain = np.exp(rng.normal(0.0, 0.35, n))
    black = rng.uniform(0.0, 0.05, n)
    photons = rng.uniform(300, 3000, n)
    read = rng.uniform(0.003, 0.015, n)
    banding = rng.normal(0, 1, (n, h, 1)) * rng.uniform(0, 0.008, n)[:, None, None]
    gamma = rng.uniform(0.8, 1.25, n)

    # work on the frames sorted by blur setting (so each setting is one contiguous matmul), unsort at the end
    order = np.argsort((sigma_level * 16 + len_u) * 16 + len_v, kind="stable")
    img = _blur(scene[order], sigma_level[order], len_u[order], len_v[order])

    def frame(values: np.ndarray) -> np.ndarray:  # per-frame scalars, in the sorted order, broadcastable
        return values[order].astype(np.float32)[:, None, None]

    # from here on, signals are in tone-table units: 0 .. TONE_LEVELS - 1 = full scale
    full = TONE_LEVELS - 1
    ru = (np.arange(w, dtype=np.float32) - (w - 1) / 2) / ((w - 1) / 2)
    rv = (np.arange(h, dtype=np.float32) - (h - 1) / 2) / ((h - 1) / 2)
    r2 = (ru[None, :] ** 2 + rv[:, None] ** 2) / 2  # 1 at the corners
    response = 1 - frame(vignette) * r2[None]
    response *= frame(gain * full)
    img *= response
    img += frame(black * full)
    np.clip(img, 0.0, full, out=img)  # saturation happens in the pixel, before the read-out noise
    sigma = img * frame(full / photons)  # shot-noise variance ...
    sigma += frame((read * full) ** 2)  # ... plus read noise
    np.sqrt(sigma, out=sigma)
    sigma *= irwin_hall_noise(rng, (n, h, w))
    sigma *= np.float32(1 / IRWIN_HALL_STD)
    img += sigma
    # per-row banding, each frame's offset into the flat tone table, and the rounding half
    low = (np.arange(n) * TONE_LEVELS).astype(np.float32)[:, None, None]
    img += (banding[order] * full + 0.5).astype(np.float32) + low
    np.clip(img, low, low + full, out=img)
    levels = np.linspace(0.0, 1.0, TONE_LEVELS)
    table = np.round(255 * levels[None, :] ** (1 / gamma[order][:, None])).astype(np.uint8).reshape(-1)
    out = np.empty((n, h, w), dtype=np.uint8)
    out[order] = np.take(table, img.astype(np.intp), mode="clip")
    return out
