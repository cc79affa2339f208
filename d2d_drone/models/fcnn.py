"""The FCNN of Crupi, Giusti, Palossi (ICRA 2024), as reconstructed here.

The paper gives 160x160 grayscale in, three 20x20 maps out (position, depth, LED), about
9.5 MMAC and ~7,500 parameters, but not the layer list. This reconstruction matches those
figures: five conv-BN-ReLU layers (one stride-1 3x3, three stride-2 3x3, one 1x1) and a
1x1 head, 9,664,000 MAC and 7,528 conv weights at width 1.0 and 160x160 input.

The network sees a frame as uint8 / 255. Its output is three logit maps; `decode_maps`
turns them into P = sigmoid, D = sigmoid * d_max, L = sigmoid and the paper's estimates.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn

from d2d_deploy.errors import D2DError

WIDTH_RANGE = (1 / 16, 32.0)  # 8 x width >= 0.5 (one channel) .. 32 x width = 1,024 channels
INPUT_SIZE_RANGE = (8, 2048)  # pixels, a multiple of 8 (three stride-2 convs)


@dataclass
class FCNNConfig:
    width: float = 1.0  # channel multiplier applied to 8, 8, 16, 32, 32
    input_size: int = 160  # square grayscale input, multiple of 8
    d_max: float = 5.0  # metres; depth map = sigmoid * d_max

    def __post_init__(self):
        lo, hi = WIDTH_RANGE
        if isinstance(self.width, bool) or not isinstance(self.width, (int, float)) or not math.isfinite(self.width) \
                or not lo <= self.width <= hi:
            raise D2DError(f"FCNN width {self.width!r} (--width): must be a number in [{lo}, {hi:g}] "
                           f"(the channel multiplier of 8, 8, 16, 32, 32)")
        lo, hi = INPUT_SIZE_RANGE
        if isinstance(self.input_size, bool) or not isinstance(self.input_size, int) or not lo <= self.input_size <= hi \
                or self.input_size % 8:
            raise D2DError(f"FCNN input size {self.input_size!r} (--input-size): must be a multiple of 8 in "
                           f"[{lo}, {hi}] pixels")
        if not (isinstance(self.d_max, (int, float)) and math.isfinite(self.d_max) and self.d_max > 0):
            raise D2DError(f"FCNN d_max {self.d_max!r}: must be a positive number of metres")

    def to_dict(self) -> dict:
        return asdict(self)


class FCNN(nn.Module):
    arch = "fcnn"

    def __init__(self, config: FCNNConfig | None = None):
        super().__init__()
        self.config = config or FCNNConfig()
        c1, c2, c3, c4, c5 = (max(1, round(c * self.config.width)) for c in (8, 8, 16, 32, 32))
        self.conv1, self.bn1, self.relu1 = nn.Conv2d(1, c1, 3, 1, 1, bias=False), nn.BatchNorm2d(c1), nn.ReLU()
        self.conv2, self.bn2, self.relu2 = nn.Conv2d(c1, c2, 3, 2, 1, bias=False), nn.BatchNorm2d(c2), nn.ReLU()
        self.conv3, self.bn3, self.relu3 = nn.Conv2d(c2, c3, 3, 2, 1, bias=False), nn.BatchNorm2d(c3), nn.ReLU()
        self.conv4, self.bn4, self.relu4 = nn.Conv2d(c3, c4, 3, 2, 1, bias=False), nn.BatchNorm2d(c4), nn.ReLU()
        self.conv5, self.bn5, self.relu5 = nn.Conv2d(c4, c5, 1, 1, 0, bias=False), nn.BatchNorm2d(c5), nn.ReLU()
        self.head = nn.Conv2d(c5, 3, 1, 1, 0, bias=True)

    @property
    def input_shape(self) -> tuple[int, int, int]:
        return (1, self.config.input_size, self.config.input_size)

    @property
    def decode_spec(self) -> dict:
        """What the quantizer needs to append the integer decode step to the head."""
        return {"d_max": self.config.d_max, "cell_px": 8}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.relu1(self.bn1(self.conv1(x)))
        x = self.relu2(self.bn2(self.conv2(x)))
        x = self.relu3(self.bn3(self.conv3(x)))
        x = self.relu4(self.bn4(self.conv4(x)))
        x = self.relu5(self.bn5(self.conv5(x)))
        return self.head(x)  # [N, 3, H/8, W/8] logits


def cell_centres(n_cells: int, cell_px: int = 8) -> torch.Tensor:
    """Image coordinate (pixels) of each map cell's centre: cell_px * k + (cell_px - 1) / 2."""
    return torch.arange(n_cells, dtype=torch.float32) * cell_px + (cell_px - 1) / 2


def decode_maps(logits: torch.Tensor, d_max: float = 5.0, cell_px: int = 8) -> dict[str, torch.Tensor]:
    """Paper decoding of [N, 3, h, w] logits -> maps and per-frame (u, v, d, led).

    (u, v) is the barycenter of P in image pixels; d = sum(D * P / sum P);
    led = sum(L * P / sum P).
    """
    p = torch.sigmoid(logits[:, 0])
    dmap = torch.sigmoid(logits[:, 1]) * d_max
    lmap = torch.sigmoid(logits[:, 2])
    h, w = p.shape[-2:]
    wsum = p.sum(dim=(1, 2)).clamp_min(1e-12)
    ys = cell_centres(h, cell_px).to(p)
    xs = cell_centres(w, cell_px).to(p)
    u = (p * xs[None, None, :]).sum(dim=(1, 2)) / wsum
    v = (p * ys[None, :, None]).sum(dim=(1, 2)) / wsum
    d = (p * dmap).sum(dim=(1, 2)) / wsum
    led = (p * lmap).sum(dim=(1, 2)) / wsum
    return {"P": p, "D": dmap, "L": lmap, "u": u, "v": v, "d": d, "led": led}
