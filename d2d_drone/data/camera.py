"""Pinhole model of the observer's camera (HM01B0 on the AI-deck, 160x160 grayscale).

Camera frame: OpenCV convention, x right, y down, z forward, metres. Image coordinates are
OpenCV's too: pixel (row r, column c) has its centre at (u, v) = (c, r) and covers
[c - 0.5, c + 0.5) x [r - 0.5, r + 0.5). This is the convention of the FCNN decoder, whose
8x8-pixel cell k has its centre at 8k + 3.5.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    fx: float = 145.0
    fy: float = 145.0
    cx: float = 80.0
    cy: float = 80.0
    width: int = 160
    height: int = 160

    def project(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[N, 3] camera-frame points -> (u, v) in pixels (float64); NaN for points with z <= 0."""
        xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        z = np.where(xyz[:, 2] > 0, xyz[:, 2], np.nan)
        return self.fx * xyz[:, 0] / z + self.cx, self.fy * xyz[:, 1] / z + self.cy

    def in_frame(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """True where (u, v) lies on the image (inside the outer edge of the border pixels)."""
        u, v = np.asarray(u), np.asarray(v)
        return (u >= -0.5) & (u < self.width - 0.5) & (v >= -0.5) & (v < self.height - 0.5)

    def intrinsics(self) -> dict:
        return {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy)}
