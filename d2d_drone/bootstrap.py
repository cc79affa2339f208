"""Paired bootstrap over frames: a confidence interval for each difference of two scored columns.

`paired_differences` draws `resamples` index vectors of the n frames, with replacement, from
numpy's default_rng(seed). On each it calls `score(idx)`, which scores every column on the
same frames, so each difference b - a is paired: the frames that are hard for one column are
hard for the other in the same resample. The interval is the percentile interval of the
resampled differences, ((1 - level) / 2, (1 + level) / 2); the point value is the difference
on all frames. An interval that contains 0 means the difference is within the test set's
resampling noise. Resamples where a metric is undefined (NaN, e.g. an AUC on one class) are
left out of that metric's interval and counted.
"""
from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence

import numpy as np

DEFAULT_RESAMPLES = 1000
DEFAULT_LEVEL = 0.95

Scores = dict[Hashable, dict[str, float]]  # column -> metric -> value


def paired_differences(score: Callable[[np.ndarray], Scores], n_frames: int,
                       pairs: Sequence[tuple[Hashable, Hashable]], resamples: int = DEFAULT_RESAMPLES,
                       seed: int = 0, level: float = DEFAULT_LEVEL) -> list[dict]:
    """-> one entry per pair (a, b): {"a", "b", "metrics": {metric: {"diff", "lo", "hi",
    "within_noise", "undefined_resamples"}}}, diff = metric(b) - metric(a)."""
    if n_frames <= 0:
        raise ValueError("bootstrap over 0 frames")
    if resamples <= 0 or not 0 < level < 1:
        raise ValueError(f"bootstrap: resamples {resamples} must be > 0 and level {level} in (0, 1)")

    def differences(scores: Scores) -> list[dict[str, float]]:
        return [{m: scores[b][m] - scores[a][m] for m in scores[a]} for a, b in pairs]

    point = differences(score(np.arange(n_frames)))
    rng = np.random.default_rng(seed)
    draws = [differences(score(rng.integers(0, n_frames, n_frames))) for _ in range(resamples)]
    q = (100 * (1 - level) / 2, 100 * (1 + level) / 2)
    out = []
    for k, (a, b) in enumerate(pairs):
        metrics = {}
        for m, diff in point[k].items():
            values = np.array([d[k][m] for d in draws], np.float64)
            finite = values[np.isfinite(values)]
            lo, hi = (float(v) for v in np.percentile(finite, q)) if finite.size else (float("nan"),) * 2
            noise = bool(lo <= 0 <= hi) if finite.size else None  # None: undefined in every resample
            metrics[m] = {"diff": float(diff), "lo": lo, "hi": hi, "within_noise": noise,
                          "undefined_resamples": int(values.size - finite.size)}
        out.append({"a": a, "b": b, "metrics": metrics})
    return out
