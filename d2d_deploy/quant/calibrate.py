"""Calibration: the activation range of every tensor, from the float network on uint8 frames.

Methods (range r of |x| over every element of every calibration frame):
  minmax      r = max |x|
  percentile  r = the 99.99th percentile of |x| (from a 4096-bin histogram, bin upper edge)
  mse         r = the clip that minimizes the expected squared error of clip + uniform rounding,
              sum_{|x|<=r} h * (r/L)^2 / 12 + sum_{|x|>r} h * (|x| - r)^2, L = 255 (uint8) | 127 (int8)
The range is capped by the layer's `cap` (ReLU6: 6; the FCNN head: the logit where the 8-bit
sigmoid saturates). Scale = r / 255 for uint8 tensors (after ReLU), r / 127 for int8 ones.
maxpool outputs keep their input's scale (QuantNet.set_scales).
"""
from __future__ import annotations

import numpy as np
import torch

from d2d_deploy.errors import DataError
from d2d_deploy.progress import progress_bar
from d2d_deploy.quant.fakequant import QuantNet

METHODS = ("minmax", "percentile", "mse")
PERCENTILE = 99.99
HIST_BINS = 4096
FALLBACK_RANGE = 1.0  # a tensor that is all zeros on the calibration frames gets this range


def _batches(frames: np.ndarray, input_scale: float, batch: int):
    for i in range(0, len(frames), batch):
        chunk = frames[i:i + batch]
        yield len(chunk), torch.from_numpy(np.ascontiguousarray(chunk.transpose(0, 3, 1, 2))).float() * input_scale


def _requantized(qnet: QuantNet) -> list:
    return [q for q in qnet.qlayers if q.op != "maxpool"]


def _range_from_hist(hist: np.ndarray, peak: float, method: str, unsigned: bool) -> float:
    edges = np.linspace(0.0, peak, len(hist) + 1)
    if method == "percentile":
        cum = np.cumsum(hist)
        k = int(np.searchsorted(cum, cum[-1] * PERCENTILE / 100.0))
        return float(edges[min(k, len(hist) - 1) + 1])
    levels = 255 if unsigned else 127
    centres = 0.5 * (edges[:-1] + edges[1:])
    clips = edges[1:]
    # suffix sums over bins above each candidate clip
    s0 = np.cumsum(hist[::-1])[::-1]
    s1 = np.cumsum((hist * centres)[::-1])[::-1]
    s2 = np.cumsum((hist * centres**2)[::-1])[::-1]
    above0 = np.append(s0[1:], 0.0)
    above1 = np.append(s1[1:], 0.0)
    above2 = np.append(s2[1:], 0.0)
    inside = s0[0] - above0
    err = inside * (clips / levels) ** 2 / 12 + above2 - 2 * clips * above1 + clips**2 * above0
    return float(clips[int(np.argmin(err))])


def calibrate(qnet: QuantNet, frames: np.ndarray, input_scale: float, method: str = "minmax",
              batch: int = 32, progress: bool = True) -> dict[str, dict]:
    """Set qnet's tensor scales from uint8 frames [N, H, W, C]; return per tensor
    {"range", "peak", "scale", "capped"} (ranges in the float network's units)."""
    if method not in METHODS:
        raise DataError(f"calibration method '{method}' is unknown; one of: {', '.join(METHODS)}")
    if len(frames) == 0:
        raise DataError("the calibration set is empty (0 frames)")
    layers = _requantized(qnet)
    peaks = {q.output: 0.0 for q in layers}
    hists = {q.output: np.zeros(HIST_BINS) for q in layers}
    passes = ["peaks"] + (["histogram"] if method != "minmax" else [])
    with torch.no_grad():
        for p, what in enumerate(passes, 1):
            bar = progress_bar(total=len(frames), desc=f"calibrate {method} ({p}/{len(passes)}: {what})", unit="frame",
                               enabled=progress, dynamic_ncols=True, mininterval=1.0)
            for n, x in _batches(frames, input_scale, batch):
                values = qnet.run(x, "float")
                for q in layers:
                    a = values[q.output].abs()
                    if what == "peaks":
                        peaks[q.output] = max(peaks[q.output], float(a.max()))
                    elif peaks[q.output] > 0:
                        hists[q.output] += torch.histc(a.double(), HIST_BINS, 0.0, peaks[q.output]).numpy()
                bar.update(n)
            bar.close()
    stats: dict[str, dict] = {"input": {"range": 255 * input_scale, "peak": 255 * input_scale,
                                        "scale": input_scale, "capped": False}}
    for q in layers:
        peak = peaks[q.output]
        r = peak if method == "minmax" or peak == 0 else _range_from_hist(hists[q.output], peak, method, q.unsigned)
        capped = q.cap is not None and r > q.cap
        r = min(r, q.cap) if q.cap is not None else r
        if r <= 0:
            r = FALLBACK_RANGE
        stats[q.output] = {"range": r, "peak": peak, "scale": r / (255 if q.unsigned else 127), "capped": capped}
    qnet.set_scales({name: s["scale"] for name, s in stats.items()})
    for q in qnet.qlayers:
        if q.op == "maxpool":
            stats[q.output] = dict(stats[q.inputs[0]], inherited_from=q.inputs[0])
    return stats
