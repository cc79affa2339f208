"""gap8_runtime kernels vs d2d_deploy.sim, bit for bit, on random tiles.

A C driver (tests/kernel_harness/kernel_driver.c) is built with gcc -O2 -std=c99 -Wall -Wextra
-Werror -fsanitize=address,undefined and runs every kernel on random tiles written here: odd
sizes, padding on each edge, a tile's output channels as a sub-range of a bigger weight array,
in_c not a multiple of 4, 1/2/3/8 cores, both input signedness variants, uint8 / int8 / narrow
clamp ranges. The expected bytes come from d2d_deploy.sim (the golden integer semantics), never
from the C. The same cases also run through the Xpulp SIMD code path (built on the host with
ASan; d2d_deploy/gap8_runtime/include/d2d_xpulp.h then uses its host emulation of the instructions,
which keeps signed and unsigned lanes apart). The runtime's
host backend (DMA, L1, fork) is checked, including that ASan catches a write past an L1
allocation; @pytest.mark.cross runs conv tiles and the runtime on rv32 under QEMU.
"""
from __future__ import annotations

import shutil
import struct
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from d2d_deploy import kernel_select, runtime_build, sim
from d2d_deploy.ir import Layer, conv_out_size

HARNESS = Path(__file__).parent / "kernel_harness"
HOST_FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsanitize=address,undefined",
              "-fno-sanitize-recover=all", *runtime_build.RUNTIME_DEFINES]
# the Xpulp-path build checks loop logic and bounds: ASan only (UBSan's overflow checks of the
# whole kernel file again would double the suite's compile time for no new coverage)
XPULP_FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-fsanitize=address", "-DD2D_USE_XPULP",
               *runtime_build.RUNTIME_DEFINES, "-fno-strict-aliasing"]
KERNEL_IDS = {
    "d2d_conv2d_u8_s8": 0, "d2d_conv2d_s8_s8": 1, "d2d_conv1x1_u8_s8": 2, "d2d_conv1x1_s8_s8": 3,
    "d2d_conv2d_c1_u8_s8": 4, "d2d_conv2d_c1_s8_s8": 5, "d2d_dwconv2d_u8_s8": 6, "d2d_dwconv2d_s8_s8": 7,
    "d2d_maxpool_u8": 8, "d2d_maxpool_s8": 9, "d2d_avgpool_u8": 10, "d2d_avgpool_s8": 11,
    "d2d_add_u8_u8": 12, "d2d_add_u8_s8": 13, "d2d_add_s8_u8": 14, "d2d_add_s8_s8": 15,
    "d2d_linear_u8_s8": 16, "d2d_linear_s8_s8": 17, "d2d_decode_s8": 18,
}
CASE_MAGIC = 0x6B326432
N_PARAMS = 24
X_RANGE = {"u8": (0, 255), "s8": (-128, 127)}
CLAMPS = [(0, 255), (-128, 127), (0, 100), (-20, 60)]


@dataclass
class Case:
    """One kernel call: inputs, parameters and the sim's expected output bytes."""

    name: str
    kernel: str
    n_cores: int
    params: list[int]
    in0: np.ndarray
    expected: np.ndarray  # int64 values; compared as bytes (two's complement for int8)
    in1: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    weight: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    kappa: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    lambda_: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    lut: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    w_off: int = 0
    kl_off: int = 0

    def pack(self) -> bytes:
        prm = list(self.params) + [0] * (N_PARAMS - len(self.params))
        n_out = len(self.expected_bytes())
        head = [CASE_MAGIC, KERNEL_IDS[self.kernel], self.n_cores, *prm, self.in0.size, self.in1.size,
                self.weight.size, self.kappa.size, self.lambda_.size, self.lut.size, n_out, self.w_off,
                self.kl_off]
        return b"".join([struct.pack(f"<{len(head)}i", *head), _bytes(self.in0), _bytes(self.in1),
                         _bytes(self.weight), self.kappa.astype("<i4").tobytes(),
                         self.lambda_.astype("<i4").tobytes(), _bytes(self.lut)])

    def expected_bytes(self) -> bytes:
        if self.kernel == "d2d_decode_s8":
            return self.expected.astype("<i4").tobytes()
        return _bytes(self.expected)


def _bytes(a: np.ndarray) -> bytes:
    return (np.asarray(a, dtype=np.int64).ravel() & 0xFF).astype(np.uint8).tobytes()


def requant_params(rng, w_rows: np.ndarray, lo: int, hi: int, acc: np.ndarray):
    """kappa, lambda, shift satisfying the quantizer's bound |kappa|*255*sum|w| + |lambda| < 2^31
    per channel (rows of w_rows), scaled from the actual accumulators acc [..., C] so that most
    outputs land inside [lo, hi] and some beyond each end (both clamp paths are exercised)."""
    sums = np.abs(w_rows.reshape(w_rows.shape[0], -1)).sum(axis=1)
    bound = 255 * np.maximum(sums, 1)
    kmax = np.maximum(np.minimum(2**16, (2**30) // bound), 1)
    kappa = rng.integers(1, kmax + 1) * rng.choice([-1, 1], size=bound.shape)
    scaled = acc.reshape(-1, acc.shape[-1]) * kappa
    spread = max(float(scaled.std()), 1.0)
    # map about +-1.5 standard deviations onto the clamp range: ~13% of outputs clamp
    shift = int(np.clip(np.round(np.log2(3 * spread / max(hi - lo, 1))), 0, 31))
    centre = (lo + hi) / 2 * 2.0**shift - scaled.mean(axis=0)
    jitter = rng.normal(0, 0.3 * spread, size=bound.shape)
    lam = np.round(centre + jitter).astype(np.int64) + ((1 << shift) >> 1)
    room = 2**31 - 1 - np.abs(kappa) * bound
    return kappa.astype(np.int64), np.clip(lam, -room, room), shift


def rand_x(rng, shape, t: str) -> np.ndarray:
    lo, hi = X_RANGE[t]
    return rng.integers(lo, hi + 1, size=shape).astype(np.int64)


def conv_case(rng, name, kernel, t, n_cores, in_hw, in_c, out_c, k, s, pad, clamp=(0, 255), extra_rows=0):
    """A conv tile; the weight array holds extra_rows more channels around the tile's."""
    (in_h, in_w), (kh, kw), (sh, sw), (pt, pl, pb, pr) = in_hw, k, s, pad
    out_h, out_w = conv_out_size(in_h, kh, sh, pt, pb), conv_out_size(in_w, kw, sw, pl, pr)
    assert out_h >= 1 and out_w >= 1, name
    x = rand_x(rng, (1, in_h, in_w, in_c), t)
    w_all = rng.integers(-127, 128, size=(out_c + extra_rows, kh, kw, in_c))
    off = int(rng.integers(0, extra_rows + 1))
    w = w_all[off:off + out_c]
    acc = sim.conv_acc(x, w, (kh, kw), (sh, sw), pad)
    kappa_t, lam_t, shift = requant_params(rng, w, *clamp, acc)
    kappa = rng.integers(-1000, 1000, size=out_c + extra_rows)
    lam = rng.integers(-1000, 1000, size=out_c + extra_rows)
    kappa[off:off + out_c], lam[off:off + out_c] = kappa_t, lam_t
    y = sim.requantize(acc, kappa_t, lam_t, shift, *clamp, layer=name)
    prm = [in_h, in_w, in_c, out_h, out_w, out_c, kh, kw, sh, sw, pt, pl, pb, pr, shift, *clamp]
    return Case(name, kernel, n_cores, prm, x, y, weight=w_all, kappa=kappa, lambda_=lam, w_off=off, kl_off=off)


def conv_cases(rng) -> list[Case]:
    cases = []
    # general conv: kernel shapes, strides, every padding edge, in_c % 4 != 0, out_c % 4 != 0
    shapes = [((3, 3), (1, 1)), ((3, 3), (2, 2)), ((5, 5), (2, 2)), ((3, 1), (1, 2)), ((1, 3), (2, 1)),
              ((2, 2), (2, 2)), ((4, 3), (3, 1)), ((3, 3), (3, 3))]
    for i, (k, s) in enumerate(shapes):
        for t in ("u8", "s8"):
            in_c = int(rng.choice([2, 3, 4, 5, 8, 12, 16]))
            out_c = int(rng.choice([1, 3, 4, 5, 8, 9, 16]))
            pad = tuple(int(rng.integers(0, max(k[e % 2], 1))) for e in range(4))
            in_hw = (int(rng.integers(k[0], 14)), int(rng.integers(k[1], 15)))
            n = [1, 2, 3, 8][(i + len(t)) % 4]
            cases.append(conv_case(rng, f"conv{k}s{s}_{t}_c{in_c}to{out_c}_p{pad}_n{n}", f"d2d_conv2d_{t}_s8", t, n,
                                   in_hw, in_c, out_c, k, s, pad, clamp=CLAMPS[i % 4], extra_rows=int(rng.integers(0, 5))))
    # the FCNN's stride-2 3x3 shape at tile scale, both pads, and a tile touching one edge only
    for t, pad, n in (("u8", (1, 1, 1, 1), 8), ("u8", (0, 1, 0, 0), 2), ("s8", (1, 0, 1, 1), 3)):
        cases.append(conv_case(rng, f"conv3x3s2_c8to16_{t}_p{pad}_n{n}", f"d2d_conv2d_{t}_s8", t, n, (17, 19), 8, 16,
                               (3, 3), (2, 2), pad, clamp=(0, 255) if t == "u8" else (-128, 127), extra_rows=8))
    # the Xpulp path's 4-channel x 4-pixel interior blocks (in_c and out_c multiples of 4):
    # interior rows of 4..13 pixels (row tails of 0..3), 1..4 channel groups, 1/2/3/8 cores
    # splitting the (block, group) items mid-block and mid-row, every clamp
    for i, (k, s, in_c, out_c, in_hw, pad) in enumerate([
            ((3, 3), (1, 1), 4, 4, (6, 6), (0, 0, 0, 0)), ((3, 3), (1, 1), 8, 12, (7, 15), (1, 1, 1, 1)),
            ((3, 3), (2, 2), 8, 16, (11, 27), (1, 1, 0, 0)), ((3, 3), (1, 1), 16, 8, (5, 9), (0, 1, 0, 1)),
            ((1, 1), (1, 1), 8, 8, (3, 11), (0, 0, 0, 0)), ((2, 3), (1, 2), 12, 4, (6, 29), (1, 0, 1, 1))]):
        for t in ("u8", "s8"):
            n = [1, 2, 3, 8][(i + len(t)) % 4]
            cases.append(conv_case(rng, f"conv4x4blk{k}s{s}_{t}_c{in_c}to{out_c}_{in_hw}_n{n}", f"d2d_conv2d_{t}_s8", t,
                                   n, in_hw, in_c, out_c, k, s, pad, clamp=CLAMPS[(i + len(t)) % 4], extra_rows=4))
    # windows entirely inside the padding (pad >= kernel): acc = 0
    cases.append(conv_case(rng, "conv2x2_pad_only_windows", "d2d_conv2d_u8_s8", "u8", 2, (3, 4), 3, 5, (2, 2), (1, 1),
                           (2, 0, 2, 3)))
    # pointwise: stride, padding, channel counts around multiples of 4 and 8
    for i, (in_c, out_c, s, pad) in enumerate([(32, 3, 1, (0, 0, 0, 0)), (7, 6, 1, (0, 0, 0, 0)), (12, 9, 2, (0, 0, 0, 0)),
                                              (5, 4, 1, (1, 0, 0, 1)), (16, 17, 1, (0, 0, 0, 0)), (1, 5, 1, (0, 0, 0, 0))]):
        for t in ("u8", "s8"):
            cases.append(conv_case(rng, f"pw_{t}_c{in_c}to{out_c}_s{s}_p{pad}", f"d2d_conv1x1_{t}_s8", t, [1, 2, 8][i % 3],
                                   (int(rng.integers(1, 9)), int(rng.integers(1, 12))), in_c, out_c, (1, 1), (s, s), pad,
                                   clamp=CLAMPS[(i + 1) % 4], extra_rows=3))
    # out_c % 4 == 3: the last 3 channels in 3-channel x 4-pixel blocks (Xpulp), alone (the FCNN
    # head's 20x20 32 -> 3 tile on 8 cores) and after full groups, the cores' runs split inside blocks
    for i, (in_c, out_c, k, pad, hw, n) in enumerate([(32, 3, (1, 1), (0, 0, 0, 0), (20, 20), 8),
                                                      (16, 7, (1, 1), (0, 0, 0, 0), (5, 7), 3),
                                                      (8, 11, (1, 1), (0, 0, 0, 0), (4, 9), 8),
                                                      (16, 3, (3, 3), (1, 1, 1, 1), (7, 9), 8),
                                                      (8, 7, (3, 3), (0, 1, 1, 0), (6, 8), 3)]):
        t = ("u8", "s8")[i % 2]
        kind = "conv1x1" if k == (1, 1) else "conv2d"
        cases.append(conv_case(rng, f"tail3_{kind}_{t}_c{in_c}to{out_c}_n{n}", f"d2d_{kind}_{t}_s8", t, n, hw, in_c,
                               out_c, k, (1, 1), pad, clamp=CLAMPS[i % 4], extra_rows=2))
    # single input channel: the 3x3 stride-1 sliding path on every padding pattern and tiny
    # widths (no interior column); other shapes fall back to the general conv
    c1 = [((3, 3), (1, 1), (1, 1, 1, 1), (16, 21)), ((3, 3), (1, 1), (0, 0, 0, 0), (9, 7)),
          ((3, 3), (1, 1), (1, 0, 0, 1), (8, 5)), ((3, 3), (1, 1), (0, 2, 2, 0), (6, 3)),
          ((3, 3), (1, 1), (1, 1, 1, 1), (1, 1)), ((3, 3), (1, 1), (1, 1, 1, 1), (2, 2)),
          ((5, 5), (2, 2), (2, 2, 2, 2), (11, 9)), ((3, 3), (2, 2), (1, 1, 1, 1), (10, 10))]
    for i, (k, s, pad, hw) in enumerate(c1):
        for t in ("u8", "s8"):
            cases.append(conv_case(rng, f"c1_{t}_{k}s{s}_p{pad}_{hw}", f"d2d_conv2d_c1_{t}_s8", t, [1, 2, 3, 8][i % 4],
                                   hw, 1, int(rng.choice([1, 3, 8])), k, s, pad, clamp=CLAMPS[i % 4], extra_rows=2))
    # the Xpulp path's 8-pixel passes: a pass leaving the row on the right (out_w 16, pad 1),
    # 2 pixels of padding on one side, a last odd pixel, more channels than one record chunk (16)
    for i, (pad, hw, out_c) in enumerate([((1, 1, 1, 1), (5, 16), 8), ((0, 2, 1, 2), (4, 19), 20),
                                          ((2, 0, 0, 1), (6, 25), 17), ((1, 1, 1, 1), (3, 4), 16)]):
        for t in ("u8", "s8"):
            cases.append(conv_case(rng, f"c1_pass_{t}_p{pad}_{hw}_c{out_c}", f"d2d_conv2d_c1_{t}_s8", t, [2, 8, 3, 1][i],
                                   hw, 1, out_c, (3, 3), (1, 1), pad, clamp=CLAMPS[(i + 1) % 4], extra_rows=2))
    return cases


def dw_case(rng, name, t, n_cores, in_hw, C, k, s, pad, clamp):
    (in_h, in_w), (kh, kw), (sh, sw), (pt, pl, pb, pr) = in_hw, k, s, pad
    out_h, out_w = conv_out_size(in_h, kh, sh, pt, pb), conv_out_size(in_w, kw, sw, pl, pr)
    x = rand_x(rng, (1, in_h, in_w, C), t)
    w = rng.integers(-127, 128, size=(C, kh, kw))
    acc = sim.dwconv_acc(x, w, k, s, pad)
    kappa, lam, shift = requant_params(rng, w, *clamp, acc)
    y = sim.requantize(acc, kappa, lam, shift, *clamp, layer=name)
    prm = [in_h, in_w, C, out_h, out_w, C, kh, kw, sh, sw, pt, pl, pb, pr, shift, *clamp]
    return Case(name, f"d2d_dwconv2d_{t}_s8", n_cores, prm, x, y, weight=w, kappa=kappa, lambda_=lam)


def dw_cases(rng) -> list[Case]:
    cases = []
    for i, (k, s, pad) in enumerate([((3, 3), (1, 1), (1, 1, 1, 1)), ((3, 3), (1, 1), (0, 1, 2, 0)),
                                     ((3, 3), (2, 2), (1, 1, 1, 1)), ((5, 3), (1, 2), (2, 1, 2, 1))]):
        for t in ("u8", "s8"):
            hw = (int(rng.integers(5, 12)), int(rng.integers(5, 12)))
            cases.append(dw_case(rng, f"dw_{t}_{k}s{s}_p{pad}", t, [1, 2, 8, 3][i], hw, int(rng.choice([3, 5, 8])),
                                 k, s, pad, CLAMPS[(i + 2) % 4]))
    return cases


def pool_cases(rng) -> list[Case]:
    cases = []
    for i, (k, s, pad) in enumerate([((2, 2), (2, 2), (0, 0, 0, 0)), ((3, 3), (2, 2), (1, 1, 1, 1)),
                                     ((3, 2), (1, 2), (0, 1, 2, 0)), ((2, 2), (1, 1), (2, 0, 0, 2))]):
        for t in ("u8", "s8"):
            (kh, kw), (sh, sw), (pt, pl, pb, pr) = k, s, pad
            in_h, in_w, C = int(rng.integers(kh, 11)), int(rng.integers(kw, 12)), int(rng.choice([1, 3, 8]))
            out_h, out_w = conv_out_size(in_h, kh, sh, pt, pb), conv_out_size(in_w, kw, sw, pl, pr)
            x = rand_x(rng, (1, in_h, in_w, C), t)
            geo = [in_h, in_w, C, out_h, out_w, C, kh, kw, sh, sw, pt, pl, pb, pr]
            n = [1, 2, 3, 8][i]
            y = sim.window_max(x, k, s, pad, X_RANGE[t][0])
            cases.append(Case(f"maxpool_{t}_{k}s{s}_p{pad}", f"d2d_maxpool_{t}", n, geo + [0, 0, 0], x, y))
            clamp = CLAMPS[i]
            acc = sim.window_sum(x, k, s, pad)
            kappa, lam, shift = requant_params(rng, np.ones((C, kh * kw), np.int64), *clamp, acc)
            y = sim.requantize(acc, kappa, lam, shift, *clamp, layer="avgpool")
            cases.append(Case(f"avgpool_{t}_{k}s{s}_p{pad}", f"d2d_avgpool_{t}", n, geo + [shift, *clamp], x, y,
                              kappa=kappa, lambda_=lam))
    # global average pool: the window is the whole tile
    x = rand_x(rng, (1, 5, 7, 16), "u8")
    acc = sim.window_sum(x, (5, 7), (1, 1), (0, 0, 0, 0))
    kappa, lam, shift = requant_params(rng, np.ones((16, 35), np.int64), 0, 255, acc)
    y = sim.requantize(acc, kappa, lam, shift, 0, 255, layer="gap")
    cases.append(Case("global_avgpool", "d2d_avgpool_u8", 8, [5, 7, 16, 1, 1, 16, 5, 7, 1, 1, 0, 0, 0, 0, shift, 0, 255],
                      x, y, kappa=kappa, lambda_=lam))
    return cases


def add_cases(rng) -> list[Case]:
    cases = []
    for i, (t0, t1) in enumerate([("u8", "u8"), ("u8", "s8"), ("s8", "u8"), ("s8", "s8")]):
        for n_el, n in ((1, 1), (37, 3), (1000, 8)):
            x0, x1 = rand_x(rng, (1, 1, 1, n_el), t0), rand_x(rng, (1, 1, 1, n_el), t1)
            lo, hi = CLAMPS[(i + n) % 4]
            k0, k1 = (int(v) for v in rng.integers(-(2**14), 2**14, size=2))
            mix = k0 * x0 + k1 * x1
            shift = int(np.clip(np.round(np.log2(3 * max(float(mix.std()), 1.0) / (hi - lo))), 0, 20))
            lam = int((lo + hi) / 2 * 2**shift - mix.mean()) + ((1 << shift) >> 1)
            layer = Layer("add", "add", ["a", "b"], "y", kappa=np.array([k0]), kappa2=np.array([k1]),
                          lambda_=np.array([lam]), shift=shift, out_lo=lo, out_hi=hi)
            y = sim.add_requant(x0, x1, layer)
            cases.append(Case(f"add_{t0}_{t1}_n{n_el}", f"d2d_add_{t0}_{t1}", n, [n_el, k0, k1, lam, shift, lo, hi],
                              x0, y, in1=x1))
    return cases


def linear_cases(rng) -> list[Case]:
    cases = []
    for i, (in_shape, out_c, n) in enumerate([((1, 1, 7), 5, 1), ((2, 3, 5), 9, 2), ((4, 4, 8), 16, 8),
                                              ((1, 1, 300), 3, 3), ((5, 5, 32), 10, 8)]):
        for t in ("u8", "s8"):
            x = rand_x(rng, (1, *in_shape), t)
            in_n = int(np.prod(in_shape))
            extra = int(rng.integers(0, 4))
            w_all = rng.integers(-127, 128, size=(out_c + extra, in_n))
            off = int(rng.integers(0, extra + 1))
            clamp = CLAMPS[i % 4]
            acc = sim.linear_acc(x, w_all[off:off + out_c])
            kappa_t, lam_t, shift = requant_params(rng, w_all[off:off + out_c], *clamp, acc)
            kappa, lam = np.zeros(out_c + extra, np.int64), np.zeros(out_c + extra, np.int64)
            kappa[off:off + out_c], lam[off:off + out_c] = kappa_t, lam_t
            y = sim.requantize(acc, kappa_t, lam_t, shift, *clamp, layer="fc")
            prm = [in_n, out_c] + [0] * 12 + [shift, *clamp]
            cases.append(Case(f"linear_{t}_{in_n}to{out_c}_n{n}", f"d2d_linear_{t}_s8", n, prm, x, y, weight=w_all,
                              kappa=kappa, lambda_=lam, w_off=off, kl_off=off))
    return cases


def decode_cases(rng) -> list[Case]:
    """The map split over n cores (shares crossing rows), rows longer than the kernel's int32
    segment (2048 cells), the S == 0 fallback, and tables at 255 (the largest int32 segment sums)."""
    cases = []
    for i, (h, w, d_max, cell, n) in enumerate([(20, 20, 5000, 8, 8), (3, 7, 1234, 5, 3), (1, 1, 9999, 1, 1),
                                                (6, 4, 3000, 16, 8), (20, 20, 5000, 8, 1), (5, 3, 777, 2, 8),
                                                (2, 2100, 5000, 1, 1), (2, 2100, 4321, 3, 3)]):
        x = rand_x(rng, (1, h, w, 3), "s8")
        lut = rng.integers(0, 256, size=(3, 256))
        if i in (1, 2):
            lut[0, :] = 0  # position map sums to 0: every cell weighs 1 (the fallback branch)
        if i == 6:
            lut[:] = 255
        y = sim.decode(x, lut, d_max, cell)[0]
        cases.append(Case(f"decode_{h}x{w}_cell{cell}_n{n}", "d2d_decode_s8", n, [h, w, d_max, cell], x, y, lut=lut))
    return cases


def all_cases() -> list[Case]:
    rng = np.random.default_rng(20240614)
    return conv_cases(rng) + dw_cases(rng) + pool_cases(rng) + add_cases(rng) + linear_cases(rng) + decode_cases(rng)


def compile_objects(cc: str, jobs: list[tuple[Path, list[str], Path]]) -> list[Path]:
    """Compile each (source, flags, object) job, two at a time (the sanitizer builds are slow)."""
    inc = [f"-I{d}" for d in runtime_build.runtime_include_dirs()]

    def one(job: tuple[Path, list[str], Path]) -> Path:
        src, cflags, obj = job
        obj.parent.mkdir(parents=True, exist_ok=True)
        res = subprocess.run([cc, *cflags, *inc, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        assert res.returncode == 0, f"{src.name} does not compile with {' '.join(cflags)}:\n{res.stderr}"
        return obj

    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(one, jobs))


def link(exe: Path, cc: str, flags: list[str], objects: list[Path]) -> Path:
    res = subprocess.run([cc, *flags, *map(str, objects), "-o", str(exe)], capture_output=True, text=True)
    assert res.returncode == 0, f"{exe.name} does not link:\n{res.stderr}"
    return exe


def run_cases(cmd: list[str], workdir: Path, cases: list[Case], timeout: float = 120) -> list[tuple[int, bytes]]:
    """Write the cases, run the driver, split its output into (coverage violations, bytes) per case."""
    (workdir / "cases.bin").write_bytes(b"".join(c.pack() for c in cases))
    res = subprocess.run(cmd, cwd=workdir, capture_output=True, timeout=timeout)
    assert res.returncode == 0, f"driver failed ({res.returncode}):\n{res.stderr.decode(errors='replace')[-4000:]}"
    data, pos, out = (workdir / "out.bin").read_bytes(), 0, []
    for c in cases:
        n = len(c.expected_bytes())
        out.append((struct.unpack_from("<i", data, pos)[0], data[pos + 4:pos + 4 + n]))
        pos += 4 + n
    assert pos == len(data), "driver output length mismatch"
    return out


def check(cases: list[Case], results) -> None:
    failures = []
    for c, (bad, got) in zip(cases, results):
        want = c.expected_bytes()
        if got != want:
            diff = [i for i in range(len(want)) if got[i] != want[i]]
            failures.append(f"{c.name} ({c.kernel}, {c.n_cores} cores): {len(diff)} of {len(want)} bytes differ, "
                            f"first at {diff[0]}: got {got[diff[0]]} expected {want[diff[0]]}")
        elif bad:
            failures.append(f"{c.name}: {bad} output bytes written by no core or by several with different values")
    assert not failures, "\n".join(failures)


@pytest.fixture(scope="module")
def cases() -> list[Case]:
    return all_cases()


@pytest.fixture(scope="module")
def host_drivers(tmp_path_factory) -> dict[str, Path]:
    """The driver with ASan + UBSan, portable, and Xpulp-emulating (only the sources with an
    Xpulp path are rebuilt for the latter, with ASan)."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    tmp = tmp_path_factory.mktemp("kernels_host")
    sources = runtime_build.runtime_sources("host") + [HARNESS / "kernel_driver.c"]
    simd = [p for p in sources if "D2D_USE_XPULP" in p.read_text()]
    assert {p.name for p in simd} == {"d2d_conv.c", "d2d_conv_plane.c", "d2d_linear.c", "d2d_pad.c"}, "Xpulp paths moved: update this test"
    objects = compile_objects("gcc", [(p, XPULP_FLAGS, tmp / "xpulp" / f"{p.stem}.o") for p in simd]
                              + [(p, HOST_FLAGS, tmp / "portable" / f"{p.stem}.o") for p in sources])
    xpulp, portable = objects[:len(simd)], objects[len(simd):]
    swapped = [next((x for x in xpulp if x.stem == o.stem), o) for o in portable]
    return {"portable": link(tmp / "driver", "gcc", HOST_FLAGS, portable),
            "xpulp": link(tmp / "driver_xpulp", "gcc", HOST_FLAGS, swapped)}


def host_run(exe: Path, cases: list[Case]):
    return run_cases([str(exe), "cases.bin", "out.bin"], exe.parent, cases)


def test_kernels_match_sim_host(cases, host_drivers):
    check(cases, host_run(host_drivers["portable"], cases))


def test_kernels_xpulp_path_matches_sim_host(cases, host_drivers):
    check(cases, host_run(host_drivers["xpulp"], cases))


def test_reference_catches_a_wrong_kernel(cases, host_drivers):
    """The comparison can fail: one flipped expected byte is reported with its case."""
    c = next(c for c in cases if c.kernel == "d2d_conv2d_u8_s8")
    broken = Case(**{**c.__dict__, "expected": c.expected.copy()})
    broken.expected.flat[0] = (broken.expected.flat[0] + 1) % 256
    with pytest.raises(AssertionError, match="bytes differ"):
        check([broken], host_run(host_drivers["portable"], [broken]))


def test_kernel_function_rule():
    assert kernel_select.kernel_function("conv", (3, 3), 1, ["uint8"]) == "d2d_conv2d_c1_u8_s8"
    assert kernel_select.kernel_function("conv", (1, 1), 1, ["uint8"]) == "d2d_conv1x1_u8_s8"
    assert kernel_select.kernel_function("conv", (3, 3), 8, ["int8"]) == "d2d_conv2d_s8_s8"
    assert kernel_select.kernel_function("add", (1, 1), 8, ["int8", "uint8"]) == "d2d_add_s8_u8"
    assert kernel_select.kernel_function("decode", (1, 1), 3, ["int8"]) == "d2d_decode_s8"
    header = (runtime_build.RUNTIME_DIR / "include" / "d2d_kernels.h").read_text()
    for name in KERNEL_IDS:
        assert f" {name}(" in header, name
    assert all(kernel_select.scratch_bytes(op, 8) == 0 for op in ("conv", "dwconv", "linear", "maxpool"))


def test_decode_scratch_is_the_size_of_its_sums(tmp_path):
    """kernel_select's decode scratch (n_cores x DECODE_SUMS_BYTES + the alignment slack) holds
    n_cores d2d_decode_sums_t: the struct's size as each compiler at hand sees it."""
    assert kernel_select.scratch_bytes("decode", 8) == 8 * kernel_select.DECODE_SUMS_BYTES + 4
    src = tmp_path / "sums_size.c"
    src.write_text('#include "d2d_kernels.h"\n'
                   "typedef char size_check[sizeof(d2d_decode_sums_t) == SUMS_BYTES ? 1 : -1];\n")
    compilers = [cc for cc in ("gcc", "riscv64-unknown-elf-gcc") if shutil.which(cc)]
    if not compilers:
        pytest.skip("no C compiler")
    inc = [f"-I{d}" for d in runtime_build.runtime_include_dirs()]
    for cc in compilers:
        arch = ["-march=rv32imc", "-mabi=ilp32", "-ffreestanding"] if cc.startswith("riscv") else []
        for size, ok in ((kernel_select.DECODE_SUMS_BYTES, True), (kernel_select.DECODE_SUMS_BYTES + 8, False)):
            res = subprocess.run([cc, *arch, *inc, f"-DSUMS_BYTES={size}", "-c", str(src), "-o", str(tmp_path / "s.o")],
                                 capture_output=True, text=True)
            assert (res.returncode == 0) == ok, (cc, size, res.stderr)


@pytest.fixture(scope="module")
def runtime_driver_host(tmp_path_factory) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("gcc not installed")
    tmp = tmp_path_factory.mktemp("runtime_host")
    sources = [p for p in runtime_build.runtime_sources("host") if "backends" in p.parts] + [HARNESS / "runtime_driver.c"]
    objects = compile_objects("gcc", [(p, HOST_FLAGS, tmp / f"{p.stem}.o") for p in sources])
    return link(tmp / "runtime_driver", "gcc", HOST_FLAGS, objects)


def test_host_runtime_dma_l1_fork(runtime_driver_host):
    res = subprocess.run([str(runtime_driver_host), "ok"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "ok dma_counter" in res.stdout, res.stdout + res.stderr
    assert "d2d_l1_alloc(1): L1 exhausted (140 of 140 bytes used)" in res.stdout  # says why NULL


@pytest.mark.parametrize("mode, message", [
    ("past_alloc", "AddressSanitizer: use-after-poison"),  # inside the block, past the allocation
    ("past_block", "AddressSanitizer: heap-buffer-overflow"),  # past the exactly-sized L1 block
    ("wait_unissued", "d2d_dma_wait: job"),
    ("dma_too_big", "70000 bytes is outside 1..65535 bytes"),
    ("too_many_outstanding", "a transfer beyond the 16 outstanding ones the DMA has counters for"),
    ("reuse_before_wait", "reused before its wait"),
])
def test_host_runtime_catches_misuse(runtime_driver_host, mode, message):
    res = subprocess.run([str(runtime_driver_host), mode], capture_output=True, text=True, timeout=60)
    assert res.returncode != 0 and message in res.stderr, res.stdout + res.stderr[-2000:]


@pytest.mark.cross
def test_rv32_runtime_counts_dma(tmp_path):
    """The rv32 runtime's DMA emulation, fork and minstret counters under QEMU."""
    if shutil.which("riscv64-unknown-elf-gcc") is None or shutil.which(runtime_build.QEMU_RV32[0]) is None:
        pytest.skip("riscv64-unknown-elf-gcc or qemu-system-riscv32 not installed")
    sources = [p for p in runtime_build.runtime_sources("rv32") if "backends" in p.parts] + [HARNESS / "runtime_driver.c"]
    objects = compile_objects("riscv64-unknown-elf-gcc", [(p, runtime_build.RV32_CFLAGS, tmp_path / f"{p.stem}.o") for p in sources])
    exe = link(tmp_path / "runtime.elf", "riscv64-unknown-elf-gcc", runtime_build.RV32_CFLAGS + runtime_build.RV32_LINK_FLAGS, objects)
    qemu = [a + ",arg=ok" if a.startswith("enable=on") else a for a in runtime_build.QEMU_RV32]
    res = subprocess.run([*qemu, str(exe)], capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    out = res.stdout + res.stderr
    assert res.returncode == 0 and "ok dma_counter" in out, out
    assert int(out.split("ok dma_counter")[1].split()[0]) > 0  # memcpy instructions were counted


@pytest.mark.cross
def test_conv_tile_bit_exact_on_rv32(tmp_path):
    """A multi-core conv tile (and a single-channel one) under QEMU, bit-exact with the sim."""
    if shutil.which("riscv64-unknown-elf-gcc") is None or shutil.which(runtime_build.QEMU_RV32[0]) is None:
        pytest.skip("riscv64-unknown-elf-gcc or qemu-system-riscv32 not installed")
    rng = np.random.default_rng(7)
    cases = [conv_case(rng, "rv32_conv3x3s2", "d2d_conv2d_u8_s8", "u8", 8, (21, 17), 8, 12, (3, 3), (2, 2),
                       (1, 1, 1, 1), extra_rows=4),
             conv_case(rng, "rv32_conv_s8_c5", "d2d_conv2d_s8_s8", "s8", 3, (9, 11), 5, 7, (3, 3), (1, 1),
                       (1, 0, 1, 1), clamp=(-128, 127)),
             conv_case(rng, "rv32_c1", "d2d_conv2d_c1_u8_s8", "u8", 2, (12, 13), 1, 8, (3, 3), (1, 1), (1, 1, 1, 1))]
    objects = compile_objects("riscv64-unknown-elf-gcc", [(p, runtime_build.RV32_CFLAGS, tmp_path / f"{p.stem}.o")
                                                          for p in runtime_build.runtime_sources("rv32") + [HARNESS / "kernel_driver.c"]])
    exe = link(tmp_path / "driver.elf", "riscv64-unknown-elf-gcc", runtime_build.RV32_CFLAGS + runtime_build.RV32_LINK_FLAGS, objects)
    # argv through semihosting (picolibc puts its own argv[0] first)
    qemu = [a + ",arg=cases.bin,arg=out.bin" if a.startswith("enable=on") else a for a in runtime_build.QEMU_RV32]
    check(cases, run_cases([*qemu, str(exe)], tmp_path, cases))
