"""Ground-truth maps of the FCNN (as in the paper): position, depth and LED maps.

Position map (channel 0): a disc of radius `radius_px` (4 px at 160 px) centred on
(proj_u, proj_v) is rendered with exact area coverage, i.e. each 160x160 pixel holds the
fraction of its area inside the disc (1 inside, the exact partial area on the edge, 0
outside), and the result is average-pooled over cells of image_size/map_size pixels (8x8).
The pooled value of a cell is therefore area(disc ∩ cell) / cell area, which is computed
here directly in closed form (no 160x160 intermediate): max value pi*16/64 = 0.785 when
the whole disc lies in one cell. Pixel convention of camera.py: pixel c covers
[c - 0.5, c + 0.5), so cell k covers [8k - 0.5, 8k + 7.5).

Depth map (channel 1) holds `distance` (metres) and LED map (channel 2) `led_status` on every
cell whose position value is > 0, and 0 elsewhere; the training loss weights them by the
position map. A frame whose target centre is outside the image (or not finite) has
all-zero maps. Cells with coverage below COVERAGE_FLOOR count as uncovered: that floor
absorbs the float64 rounding of the inclusion-exclusion sum on cells the disc misses.
"""
from __future__ import annotations

import numpy as np

COVERAGE_FLOOR = 1e-9  # fraction of a cell; float64 rounding noise is ~1e-15


def _quadrant_area(x: np.ndarray, y: np.ndarray, r: float) -> np.ndarray:
    """Signed area of the disc |p| < r intersected with the rectangle between (0, 0) and (x, y)."""
    ax, ay = np.minimum(np.abs(x), r), np.minimum(np.abs(y), r)
    # for s < x_cross the disc's upper edge sqrt(r^2 - s^2) is above ay, so the column is ay tall
    x_cross = np.sqrt(np.maximum(r * r - ay * ay, 0.0))
    m = np.minimum(ax, x_cross)

    def under_arc(s):  # integral of sqrt(r^2 - t^2) dt from 0 to s
        return 0.5 * (s * np.sqrt(np.maximum(r * r - s * s, 0.0)) + r * r * np.arcsin(np.clip(s / r, -1.0, 1.0)))

    return np.sign(x) * np.sign(y) * (ay * m + under_arc(ax) - under_arc(m))


def disc_cell_coverage(proj_u, proj_v, image_size: int = 160, map_size: int = 20,
                       radius_px: float = 4.0) -> np.ndarray:
    """float64 [N, map, map]: area of the disc inside each cell / cell area (no out-of-frame masking)."""
    if image_size % map_size:
        raise ValueError(f"image_size {image_size} px is not a multiple of map_size {map_size}")
    cell = image_size // map_size
    u = np.asarray(proj_u, dtype=np.float64).reshape(-1)
    v = np.asarray(proj_v, dtype=np.float64).reshape(-1)
    edges = np.arange(map_size + 1, dtype=np.float64) * cell - 0.5  # cell boundaries in pixel coordinates
    dx = edges[None, None, :] - u[:, None, None]  # [N, 1, map+1]
    dy = edges[None, :, None] - v[:, None, None]  # [N, map+1, 1]
    corner = _quadrant_area(dx, dy, float(radius_px))  # [N, map+1, map+1], rows = v, cols = u
    area = corner[:, 1:, 1:] - corner[:, :-1, 1:] - corner[:, 1:, :-1] + corner[:, :-1, :-1]
    return area / (cell * cell)


def gt_maps(proj_u, proj_v, distance, led_status, image_size: int = 160, map_size: int = 20,
            radius_px: float = 4.0) -> np.ndarray:
    """float32 [N, 3, map, map]: ch0 position (pooled disc coverage), ch1 depth (m), ch2 LED (0/1)."""
    u = np.asarray(proj_u, dtype=np.float64).reshape(-1)
    v = np.asarray(proj_v, dtype=np.float64).reshape(-1)
    in_frame = (u >= -0.5) & (u < image_size - 0.5) & (v >= -0.5) & (v < image_size - 0.5)
    position = disc_cell_coverage(np.where(in_frame, u, 0.0), np.where(in_frame, v, 0.0),
                                  image_size, map_size, radius_px)
    position = np.where((position > COVERAGE_FLOOR) & in_frame[:, None, None], np.clip(position, 0.0, 1.0), 0.0)
    covered = position > 0
    maps = np.empty((u.shape[0], 3, map_size, map_size), dtype=np.float32)
    maps[:, 0] = position
    maps[:, 1] = np.where(covered, np.asarray(distance, dtype=np.float64).reshape(-1)[:, None, None], 0.0)
    maps[:, 2] = np.where(covered, np.asarray(led_status, dtype=np.float64).reshape(-1)[:, None, None], 0.0)
    return maps
