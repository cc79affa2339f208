"""The paper's evaluation plots as PNG (matplotlib Agg, no display needed).

scatter_uvd.png: prediction vs ground truth for u, v (pixels) and d (metres);
px_error_hist.png: image-space error histogram with the dummy "image centre" baseline behind;
led_roc.png: ROC curves of the LED score, on the frames with the LED side in view and on all
in-view frames (models with an LED output only).
All on the in-view frames, like the metrics. Files appear in the output directory only
once every plot has been rendered.
"""
from __future__ import annotations

import math
from contextlib import ExitStack
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from d2d_deploy.atomic import atomic_path
from d2d_drone.metrics import in_view, pixel_errors, roc_curve

UNITS = {"u": "px", "v": "px", "d": "m"}


def _scatter(pred: dict, gt: dict, mask: np.ndarray, metrics: dict, title: str) -> Figure:
    fig = Figure(figsize=(12, 4), dpi=100)
    for i, k in enumerate(("u", "v", "d")):
        ax = fig.add_subplot(1, 3, i + 1)
        y, p = np.asarray(gt[k])[mask], np.asarray(pred[k])[mask]
        ax.scatter(y, p, s=3, alpha=0.4, linewidths=0)
        lo, hi = (float(min(y.min(), p.min())), float(max(y.max(), p.max()))) if y.size else (0.0, 1.0)
        ax.plot([lo, hi], [lo, hi], color="k", lw=1, ls="--", label="predicted = ground truth")
        ax.legend(loc="upper left", fontsize=8)
        ax.set_xlabel(f"ground truth {k} ({UNITS[k]})")
        ax.set_ylabel(f"predicted {k} ({UNITS[k]})")
        ax.set_title(f"{k}: R2 {metrics[k]['r2']:.3f}, Pearson {metrics[k]['pearson']:.3f}")
    fig.suptitle(f"{title}: {int(mask.sum())} frames with the target in view")
    fig.tight_layout()
    return fig


def _error_hist(pred: dict, gt: dict, mask: np.ndarray, cx: float, cy: float, title: str) -> Figure:
    u, v = np.asarray(gt["u"])[mask], np.asarray(gt["v"])[mask]
    err = pixel_errors(np.asarray(pred["u"])[mask], np.asarray(pred["v"])[mask], u, v)
    dummy = pixel_errors(np.full_like(u, cx), np.full_like(v, cy), u, v)
    fig = Figure(figsize=(6, 4), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    top = float(max(err.max(initial=1.0), dummy.max(initial=1.0)))
    bins = np.linspace(0.0, top, 50)
    ax.hist(dummy, bins=bins, color="0.7", label=f"dummy (image centre), median {np.median(dummy):.1f} px")
    ax.hist(err, bins=bins, alpha=0.8, label=f"model, median {np.median(err):.1f} px")
    ax.set_xlabel("image-space error (px)")
    ax.set_ylabel("frames")
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    return fig


def _roc(pred: dict, gt: dict, mask: np.ndarray, metrics: dict, title: str) -> Figure:
    """One ROC curve on all in-view frames, and one on those with the LED side in view if known."""
    curves = [("all in-view frames", mask, metrics["led_auc"])]
    if "led_visible" in gt and metrics.get("led_auc_visible") is not None and math.isfinite(metrics["led_auc_visible"]):
        curves.insert(0, ("LED side in view", mask & np.asarray(gt["led_visible"], dtype=bool),
                          metrics["led_auc_visible"]))
    fig = Figure(figsize=(4.5, 4.5), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    for label, frames, auc in curves:
        fpr, tpr = roc_curve(np.asarray(gt["led_status"])[frames], np.asarray(pred["led"])[frames])
        ax.plot(fpr, tpr, label=f"{label}, AUC {auc:.3f}")
    ax.plot([0, 1], [0, 1], color="k", lw=1, ls="--")
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.legend(loc="lower right")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def write_plots(pred: dict, gt: dict, metrics: dict, out_dir: str | Path, *, cx: float = 80.0, cy: float = 80.0,
                width: int = 160, height: int = 160, title: str = "") -> list[Path]:
    """Render the plots into out_dir (created if needed); returns the written paths."""
    mask = in_view(gt["u"], gt["v"], width, height)
    figures = {"scatter_uvd.png": _scatter(pred, gt, mask, metrics, title),
               "px_error_hist.png": _error_hist(pred, gt, mask, cx, cy, title)}
    if pred.get("led") is not None and metrics.get("led_auc") is not None:
        figures["led_roc.png"] = _roc(pred, gt, mask, metrics, title)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    # every file is renamed into place only after all are rendered (the temp names keep .png for savefig)
    with ExitStack() as commit:
        for name, fig in figures.items():
            fig.savefig(commit.enter_context(atomic_path(out_dir / name)))
    return [out_dir / name for name in figures]
