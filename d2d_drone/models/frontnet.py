"""The comparison baseline of the paper: a PULP-Frontnet-style pose regressor (Bonato et al.).

160x96 input (the 160x160 frame cropped to its central 96 rows), conv5x5 s2 32 + BN + ReLU
+ maxpool 2, then three blocks [conv3x3 s2, conv3x3 s1] with 32, 64, 128 channels (BN +
ReLU, no bias), and Linear(1920 -> 4) regressing (x, y, z, yaw) of the peer in the camera
frame (x right, y down, z forward, metres). For comparison with the FCNN its output is
projected to (u, v, d) with the same pinhole camera (`project_pose`).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn


@dataclass
class FrontnetConfig:
    input_h: int = 96  # rows kept from the frame (centred crop)
    input_w: int = 160
    frame_size: int = 160

    def to_dict(self) -> dict:
        return asdict(self)


def _block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU())


class Frontnet(nn.Module):
    arch = "frontnet"

    def __init__(self, config: FrontnetConfig | None = None):
        super().__init__()
        self.config = config or FrontnetConfig()
        self.stem = nn.Sequential(nn.Conv2d(1, 32, 5, 2, 2, bias=False), nn.BatchNorm2d(32), nn.ReLU(), nn.MaxPool2d(2))
        self.block1 = nn.Sequential(_block(32, 32, 2), _block(32, 32, 1))
        self.block2 = nn.Sequential(_block(32, 64, 2), _block(64, 64, 1))
        self.block3 = nn.Sequential(_block(64, 128, 2), _block(128, 128, 1))
        h, w = self.config.input_h, self.config.input_w
        for _ in range(5):  # conv s2, pool 2, three s2 blocks
            h, w = (h + 1) // 2, (w + 1) // 2
        self.fc = nn.Linear(128 * h * w, 4)

    @property
    def input_shape(self) -> tuple[int, int, int]:
        return (1, self.config.input_h, self.config.input_w)

    def crop(self, frames: torch.Tensor) -> torch.Tensor:
        """[N, 1, 160, 160] frames -> [N, 1, input_h, input_w] central vertical crop."""
        top = (frames.shape[-2] - self.config.input_h) // 2
        return frames[..., top : top + self.config.input_h, :]

    @property
    def crop_top(self) -> int:
        return (self.config.frame_size - self.config.input_h) // 2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.block3(self.block2(self.block1(self.stem(x))))
        return self.fc(torch.flatten(x, 1))  # [N, 4]: x, y, z, yaw


# m: a predicted depth below this is projected at it. The data starts at 0.3 m; a depth at or
# behind the camera has no image point, and near 0 one frame's u = fx x / z dominates an R2.
MIN_DEPTH = 0.1


def project_pose(pose: torch.Tensor, fx: float = 145.0, fy: float = 145.0, cx: float = 80.0, cy: float = 80.0):
    """(x, y, z, ...) in the camera frame -> (u, v) pixels in the full frame and distance (m),
    with z clamped to at least MIN_DEPTH (training and evaluation project alike)."""
    x, y, z = pose[:, 0], pose[:, 1], pose[:, 2].clamp_min(MIN_DEPTH)
    return fx * x / z + cx, fy * y / z + cy, torch.sqrt(x * x + y * y + z * z)
