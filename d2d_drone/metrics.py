"""The paper's accuracy metrics, in numpy only, independent of any model.

R2 and Pearson correlation per regressed output (u, v in pixels, d in metres), the image-space
error in pixels (Euclidean distance between predicted and true (u, v)) next to the dummy
predictor that always answers "image centre" (cx, cy), and the ROC AUC of the LED state.

Which frames count: u, v, d, the pixel error and the LED AUC are computed on the frames whose
target centre is in view, i.e. -0.5 <= proj_u < W - 0.5 and -0.5 <= proj_v < H - 0.5 (the
centre falls on a pixel of the image). For the other frames there is no position to regress:
the FCNN's ground-truth position map is empty and its barycenter is undefined, so scoring them
would measure the decoder's fallback, not localization.
Degenerate inputs (empty, constant, one class only) give NaN rather than an exception.

The LED state is in the image only where the LED side faces the camera. `led_auc_bounds`
gives, from the ground truth alone, the best LED AUC any predictor can reach on a set of
frames, and the best one that cannot tell which side of the target it sees can reach: with
a share f of frames showing the LED side and the states balanced on both sides, 1 - (1 - f)^2 / 2 and
1/2 + f / 2 (0.88 and 0.75 for f = 1/2). That is why the LED goal is scored on the frames
where the LED side is in view ("led_auc_visible").
"""
from __future__ import annotations

import numpy as np


def _pair(y, yhat) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y, dtype=np.float64).ravel()
    yhat = np.asarray(yhat, dtype=np.float64).ravel()
    if y.shape != yhat.shape:
        raise ValueError(f"length mismatch: {y.size} targets vs {yhat.size} predictions")
    return y, yhat


def r2(y, yhat) -> float:
    """Coefficient of determination 1 - SS_res / SS_tot (NaN if y is constant or empty)."""
    y, yhat = _pair(y, yhat)
    ss_tot = float(np.sum((y - y.mean()) ** 2)) if y.size else 0.0
    if ss_tot == 0.0:
        return float("nan")
    return 1.0 - float(np.sum((y - yhat) ** 2)) / ss_tot


def pearson(y, yhat) -> float:
    """Pearson correlation coefficient (NaN if either side is constant or empty)."""
    y, yhat = _pair(y, yhat)
    if y.size == 0:
        return float("nan")
    dy, dp = y - y.mean(), yhat - yhat.mean()
    denom = np.sqrt(np.sum(dy * dy) * np.sum(dp * dp))
    return float(np.sum(dy * dp) / denom) if denom > 0 else float("nan")


def _midranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks of x, tied values sharing the mean of their ranks."""
    _, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    ends = np.cumsum(counts)  # rank of the last member of each group of equal values
    return (ends - (counts - 1) / 2.0)[inverse]


def roc_auc(labels, scores) -> float:
    """ROC AUC as the Mann-Whitney statistic: P(score_pos > score_neg) + 0.5 P(tie).

    Exact (midranks are multiples of 1/2, summed in float64). NaN if only one class occurs.
    """
    labels = np.asarray(labels).ravel().astype(bool)
    scores = np.asarray(scores, dtype=np.float64).ravel()
    if labels.shape != scores.shape:
        raise ValueError(f"length mismatch: {labels.size} labels vs {scores.size} scores")
    n_pos = int(labels.sum())
    n_neg = labels.size - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    rank_sum = float(_midranks(scores)[labels].sum())
    return (rank_sum - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)


def roc_curve(labels, scores) -> tuple[np.ndarray, np.ndarray]:
    """(false positive rate, true positive rate) at every distinct threshold, from (0, 0) to (1, 1)."""
    labels = np.asarray(labels).ravel().astype(bool)
    scores = np.asarray(scores, dtype=np.float64).ravel()
    order = np.argsort(-scores, kind="stable")
    s, lab = scores[order], labels[order]
    last_of_group = np.r_[s[1:] != s[:-1], True]  # a threshold between distinct scores only
    tp = np.cumsum(lab)[last_of_group]
    fp = np.cumsum(~lab)[last_of_group]
    tpr = np.r_[0.0, tp / max(int(lab.sum()), 1)]
    fpr = np.r_[0.0, fp / max(int((~lab).sum()), 1)]
    return fpr, tpr


def led_auc_bounds(led_status, led_visible) -> dict[str, float]:
    """Upper bounds of the LED AUC on these frames, from the ground truth alone.

    "any": the Bayes-optimal predictor, which reads the state where the LED side is in view
    (score 1 or 0) and can only say the prior elsewhere (a score strictly between).
    "side_blind": a predictor that sees a lit LED when there is one but cannot tell "LED
    side in view and off" from "LED side hidden" (score 1 for a visible lit LED, one
    constant for every other frame). NaN if only one state occurs.
    """
    on = np.asarray(led_status).ravel().astype(bool)
    seen = np.asarray(led_visible).ravel().astype(bool)
    bayes = np.where(seen, on.astype(np.float64), 0.5)
    side_blind = (seen & on).astype(np.float64)
    return {"any": roc_auc(on, bayes), "side_blind": roc_auc(on, side_blind)}


def pixel_errors(u, v, u_true, v_true) -> np.ndarray:
    """Euclidean image-space error per frame, pixels."""
    return np.hypot(np.asarray(u, np.float64) - np.asarray(u_true, np.float64),
                    np.asarray(v, np.float64) - np.asarray(v_true, np.float64))


def in_view(u_true, v_true, width: int = 160, height: int = 160) -> np.ndarray:
    """True where the target centre falls on a pixel of the image (see the module docstring)."""
    u_true, v_true = np.asarray(u_true), np.asarray(v_true)
    return (u_true >= -0.5) & (u_true < width - 0.5) & (v_true >= -0.5) & (v_true < height - 0.5)


def _stat(fn, values: np.ndarray) -> float:
    return float(fn(values)) if values.size else float("nan")


def paper_metrics(pred: dict, gt: dict, *, cx: float = 80.0, cy: float = 80.0,
                  width: int = 160, height: int = 160) -> dict:
    """The paper's metrics on in-view frames.

    pred: {"u", "v", "d", "led"} arrays [N] (pixels, pixels, metres, score; "led" may be None
    for a model without an LED output); gt: {"u", "v", "d", "led_status"} arrays [N], and
    optionally "led_visible" (bool [N]: frames whose LED side faces the camera), which adds
    "led_auc_visible", the LED AUC on the in-view frames where the LED can be seen, and
    "led_auc_bounds" (`led_auc_bounds` of the in-view frames).
    (cx, cy) is the dummy predictor's answer, (width, height) the image size in pixels.
    Returns {"u": {"r2", "pearson"}, "v": ..., "d": ..., "px_error": {"median", "mean",
    "dummy_median", "dummy_mean"} (pixels), "led_auc", ["led_auc_visible", "led_auc_bounds"],
    "n_frames", "n_in_view"}.
    """
    mask = in_view(gt["u"], gt["v"], width, height)
    sel = {k: np.asarray(gt[k], np.float64)[mask] for k in ("u", "v", "d")}
    out: dict = {}
    for k in ("u", "v", "d"):
        p = np.asarray(pred[k], np.float64)[mask]
        out[k] = {"r2": r2(sel[k], p), "pearson": pearson(sel[k], p)}
    err = pixel_errors(np.asarray(pred["u"])[mask], np.asarray(pred["v"])[mask], sel["u"], sel["v"])
    dummy = pixel_errors(np.full_like(sel["u"], cx), np.full_like(sel["v"], cy), sel["u"], sel["v"])
    out["px_error"] = {"median": _stat(np.median, err), "mean": _stat(np.mean, err),
                       "dummy_median": _stat(np.median, dummy), "dummy_mean": _stat(np.mean, dummy)}
    led = pred.get("led")
    out["led_auc"] = None if led is None else roc_auc(np.asarray(gt["led_status"])[mask], np.asarray(led)[mask])
    if "led_visible" in gt:
        seen = mask & np.asarray(gt["led_visible"], dtype=bool)
        out["led_auc_visible"] = None if led is None else roc_auc(np.asarray(gt["led_status"])[seen],
                                                                  np.asarray(led)[seen])
        out["led_auc_bounds"] = led_auc_bounds(np.asarray(gt["led_status"])[mask],
                                               np.asarray(gt["led_visible"], dtype=bool)[mask])
    out["n_frames"] = int(mask.size)
    out["n_in_view"] = int(mask.sum())
    return out
