"""The test network zoo: small torch networks covering what the toolchain must handle.

Odd spatial sizes, channel counts not multiples of 4, depthwise + pointwise, stride 2 on odd
inputs, max / average / global average pooling, residual adds, Linear heads (after a
flatten of an HxWxC tensor, so the HWC weight permutation matters), 5x5 and 7x7 kernels,
ReLU6, functional forms (F.relu, torch.add, reshape-as-flatten, mean), int8 (no ReLU)
intermediate tensors, and a small FCNN with the integer decode.

TEST_NETWORKS = {name: (factory, (C, H, W))}; factory(seed=0) -> nn.Module in eval mode,
random-init but deterministic for a seed, with random BatchNorm statistics so folding matters.
Other stages' tests iterate over it (quantize -> ONNX / plan / codegen).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from d2d_drone.models import FCNN, FCNNConfig


def _cbr(cin: int, cout: int, k: int, s: int = 1, act: type[nn.Module] | None = nn.ReLU, groups: int = 1) -> list[nn.Module]:
    mods: list[nn.Module] = [nn.Conv2d(cin, cout, k, s, k // 2, groups=groups, bias=False), nn.BatchNorm2d(cout)]
    return mods + ([act()] if act is not None else [])


def _randomize_bn(model: nn.Module, gen: torch.Generator) -> nn.Module:
    """Random running statistics and affine parameters, so BN folding is not the identity."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm2d):
            c = m.num_features
            m.running_mean.copy_(0.2 * torch.randn(c, generator=gen))
            m.running_var.copy_(0.5 + torch.rand(c, generator=gen))
            m.weight.data.copy_(0.7 + 0.6 * torch.rand(c, generator=gen))
            m.bias.data.copy_(0.1 + 0.2 * torch.randn(c, generator=gen))
    return model


def _build(cls, seed: int, *args) -> nn.Module:
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        model = cls(*args)
        gen = torch.Generator().manual_seed(seed + 1)
        _randomize_bn(model, gen)
    return model.eval()


class OddPlain(nn.Module):
    """37x53x3: 3x3 s1 (5 ch), 3x3 s2 ReLU6 (7 ch), 5x5 s2 int8 (6 ch), maxpool 3 s2 pad 1, 1x1 head."""

    input_shape = (3, 37, 53)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.features = nn.Sequential(*_cbr(3, 5, 3), *_cbr(5, 7, 3, 2, nn.ReLU6), *_cbr(7, 6, 5, 2, act=None))
        self.pool = nn.MaxPool2d(3, 2, 1)
        self.head = nn.Conv2d(6, 3, 1)

    def forward(self, x):
        return self.head(self.pool(self.features(x)))


class Separable(nn.Module):
    """33x45x1: MobileNet-style depthwise + pointwise blocks (3x3 and 5x5 s2), global mean, Linear."""

    input_shape = (1, 33, 45)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(*_cbr(1, 6, 3, 2))
        self.dw1 = nn.Sequential(*_cbr(6, 6, 3, 1, nn.ReLU6, groups=6))
        self.pw1 = nn.Sequential(*_cbr(6, 10, 1))
        self.dw2 = nn.Sequential(*_cbr(10, 10, 5, 2, nn.ReLU6, groups=10))
        self.pw2 = nn.Sequential(*_cbr(10, 13, 1))
        self.fc = nn.Linear(13, 3)

    def forward(self, x):
        x = self.pw2(self.dw2(self.pw1(self.dw1(self.stem(x)))))
        return self.fc(x.mean((2, 3)))


class Residual(nn.Module):
    """29x31x3: stem, two residual blocks (add + ReLU; the second adds int8 + uint8), avgpool 2, Linear."""

    input_shape = (3, 29, 31)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.stem = nn.Sequential(*_cbr(3, 6, 3))
        self.b1 = nn.Sequential(*_cbr(6, 6, 3), *_cbr(6, 6, 3, act=None))
        self.down = nn.Sequential(*_cbr(6, 9, 3, 2))
        self.b2 = nn.Sequential(*_cbr(9, 9, 3, act=None))
        self.pool = nn.AvgPool2d(2)
        self.fc = nn.Linear(9 * 7 * 8, 5)

    def forward(self, x):
        x = self.stem(x)
        x = F.relu(x + self.b1(x))
        x = self.down(x)
        x = torch.relu(torch.add(self.b2(x), x))
        return self.fc(torch.flatten(self.pool(x), 1))


class PoolMix(nn.Module):
    """41x39x1: 7x7 s2 conv, maxpool 2 on an odd size, 3x3, avgpool 3 s2 pad 1, global pool, 2 Linears."""

    input_shape = (1, 41, 39)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Sequential(*_cbr(1, 5, 7, 2))
        self.pool1 = nn.MaxPool2d(2)
        self.conv2 = nn.Sequential(*_cbr(5, 9, 3))
        self.pool2 = nn.AvgPool2d(3, 2, 1)
        self.gap = nn.AdaptiveAvgPool2d(1)
        self.flat = nn.Flatten()
        self.fc1 = nn.Linear(9, 6)
        self.act = nn.ReLU()
        self.fc2 = nn.Linear(6, 2)

    def forward(self, x):
        x = self.gap(self.pool2(self.conv2(self.pool1(self.conv1(x)))))
        return self.fc2(self.act(self.fc1(self.flat(x))))


class LinearHead(nn.Module):
    """24x40x1, Frontnet-like: 5x5 s2 conv, 3x3 s2 conv with bias + BN, reshape-as-flatten of 6x10x7, 2 Linears."""

    input_shape = (1, 24, 40)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(1, 4, 5, 2, 2)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(4, 7, 3, 2, 1, bias=True)
        self.bn2 = nn.BatchNorm2d(7)
        self.fc1 = nn.Linear(7 * 6 * 10, 6)
        self.fc2 = nn.Linear(6, 3)

    def forward(self, x):
        x = self.relu(self.conv1(x))
        x = self.relu(self.bn2(self.conv2(x)))
        x = F.relu(self.fc1(x.reshape(x.shape[0], -1)))
        return self.fc2(x)


class Functional(nn.Module):
    """35x35x2: int8 intermediates feeding convs, F.relu6 / x.relu(), a residual add without ReLU,
    7x7 stride 2, a depthwise 3x3 s2 on an odd size, global mean keepdim, two outputs."""

    input_shape = (2, 35, 35)  # (C, H, W)

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(2, 6, 3, 1, 1)
        self.conv2 = nn.Conv2d(6, 6, 3, 1, 1)  # consumes an int8 tensor
        self.dw = nn.Conv2d(6, 6, 3, 2, 1, groups=6)
        self.conv3 = nn.Conv2d(6, 11, 7, 2, 3)
        self.conv4 = nn.Conv2d(6, 11, 3, 2, 1)
        self.head = nn.Conv2d(11, 2, 1)

    def forward(self, x):
        a = self.conv1(x)  # int8 (no activation)
        b = F.relu6(self.conv2(a))
        c = self.dw(b).relu()
        e = self.conv3(c) + self.conv4(c).relu()  # int8 + uint8 -> int8 (no ReLU after the add)
        return self.head(e), torch.mean(e, dim=[2, 3], keepdim=True)


def _fcnn_small() -> nn.Module:
    return FCNN(FCNNConfig(width=0.5, input_size=48))


def odd_plain(seed: int = 0) -> nn.Module:
    return _build(OddPlain, seed)


def separable(seed: int = 0) -> nn.Module:
    return _build(Separable, seed)


def residual(seed: int = 0) -> nn.Module:
    return _build(Residual, seed)


def pool_mix(seed: int = 0) -> nn.Module:
    return _build(PoolMix, seed)


def linear_head(seed: int = 0) -> nn.Module:
    return _build(LinearHead, seed)


def functional(seed: int = 0) -> nn.Module:
    return _build(Functional, seed)


def fcnn_small(seed: int = 0) -> nn.Module:
    """FCNN at width 0.5 on 48x48 frames: 6x6x3 head maps and the integer decode."""
    return _build(_fcnn_small, seed)


TEST_NETWORKS = {
    "odd_plain": (odd_plain, OddPlain.input_shape),
    "separable": (separable, Separable.input_shape),
    "residual": (residual, Residual.input_shape),
    "pool_mix": (pool_mix, PoolMix.input_shape),
    "linear_head": (linear_head, LinearHead.input_shape),
    "functional": (functional, Functional.input_shape),
    "fcnn_small": (fcnn_small, (1, 48, 48)),
}


class HeavyParams(nn.Module):
    """32x32x3 -> 10 with 1.07 MB of int8 weights on small maps (issue 12: weights over L2):
    3x3 convs 3->32 s2, 32->128 s2, 128->128 s2 (4x4 from here), 3 x 128->128, 128->192, 192->128
    (147-221 kB of weights each), global average pool, Linear 128->10."""

    input_shape = (3, 32, 32)

    def __init__(self):
        super().__init__()
        chans = [(3, 32, 2), (32, 128, 2), (128, 128, 2), (128, 128, 1), (128, 128, 1), (128, 128, 1),
                 (128, 192, 1), (192, 128, 1)]
        self.features = nn.Sequential(*[m for cin, cout, s in chans for m in _cbr(cin, cout, 3, s)])
        self.head = nn.Linear(128, 10)

    def forward(self, x):
        return self.head(torch.flatten(F.adaptive_avg_pool2d(self.features(x), 1), 1))


def heavy_params(seed: int = 0) -> nn.Module:
    return _build(HeavyParams, seed)


# Networks that do not fit the GAP8's L2 without L3 (kept out of TEST_NETWORKS, which every
# L2-only stage iterates over); the Frontnet baseline is d2d_drone.models.frontnet:Frontnet.
OVER_L2_NETWORKS = {
    "heavy_params": (heavy_params, HeavyParams.input_shape),
}
