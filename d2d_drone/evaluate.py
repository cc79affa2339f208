"""Evaluation of a checkpoint on a dataset: the paper's metrics as data, then as a text table.

`evaluate_checkpoint` loads both, runs `predict` (FCNN: decode_maps; Frontnet: project_pose
with the dataset's camera) and scores it with `paper_metrics`; `render_table` renders the
report with units; `write_json` writes any report atomically, NaN as null.
"""
from __future__ import annotations

import math
from pathlib import Path

from d2d_deploy.atomic import write_json_atomic
from d2d_drone.data import load_dataset
from d2d_deploy.errors import DataError
from d2d_drone.metrics import paper_metrics
from d2d_drone.models import load_checkpoint
from d2d_drone.train import camera_of, ground_truth, predict


def evaluate_checkpoint(checkpoint: str | Path, data: str | Path, split: int | None = None,
                        max_frames: int | None = None, batch: int = 256) -> tuple[dict, dict, dict]:
    """-> (report, predictions, ground truth); the report is JSON-ready data."""
    model = load_checkpoint(checkpoint)
    ds = load_dataset(data, split=split, max_frames=max_frames)
    if len(ds) == 0:
        raise DataError(f"dataset '{data}': no frames" + (f" in split {split}" if split is not None else ""))
    pred = predict(model, ds, model.arch, batch=batch)
    gt = ground_truth(ds)
    cam = camera_of(ds)
    size = {"width": int(ds.image.shape[2]), "height": int(ds.image.shape[1])}
    metrics = paper_metrics(pred, gt, cx=cam["cx"], cy=cam["cy"], **size)
    report = {"checkpoint": str(checkpoint), "arch": model.arch, "data": str(data), "split": split,
              "camera": {**cam, **size}, "metrics": metrics}
    return report, pred, gt


def render_table(report: dict) -> str:
    m = report["metrics"]
    split = "all splits" if report["split"] is None else f"split {report['split']}"
    lines = [f"{report['arch']} on {report['data']} ({split}): {m['n_frames']} frames, "
             f"{m['n_in_view']} with the target in view (scored)",
             f"{'output':<10}{'R2':>8}{'Pearson':>10}"]
    for k, unit in (("u", "px"), ("v", "px"), ("d", "m")):
        lines.append(f"{k + ' (' + unit + ')':<10}{m[k]['r2']:>8.3f}{m[k]['pearson']:>10.3f}")
    e = m["px_error"]
    lines.append(f"image-space error: median {e['median']:.2f} px, mean {e['mean']:.2f} px "
                 f"(dummy 'image centre': median {e['dummy_median']:.2f} px, mean {e['dummy_mean']:.2f} px)")
    if m["led_auc"] is None:
        lines.append("LED AUC: n/a (no LED output)")
    else:
        lines.append(f"LED AUC: {m['led_auc']:.3f} on all in-view frames")
        if m.get("led_auc_visible") is not None:
            b = m["led_auc_bounds"]
            lines.append(f"LED AUC: {m['led_auc_visible']:.3f} on frames with the LED side in view "
                         f"(target below the observer: the LED state is in the image)")
            lines.append(f"LED AUC bounds on all in-view frames, from the ground truth: {b['any']:.3f} for any "
                         f"predictor, {b['side_blind']:.3f} for one that cannot tell the target's top from its bottom")
    return "\n".join(lines)


def nan_to_null(obj):
    """obj with every non-finite float (NaN, inf) replaced by None, for strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: nan_to_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [nan_to_null(v) for v in obj]
    return obj


def write_json(obj, path: str | Path) -> None:
    """Write obj as JSON (NaN/inf as null) atomically, creating the directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, nan_to_null(obj), allow_nan=False)
