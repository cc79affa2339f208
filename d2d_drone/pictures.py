"""Pictures of the task: test frames with the target marked, and one frame's three output maps.

frames_grid.png: GRID_FRAMES test frames in which the target is in view (the first ones of the
file, in order), each with the ground-truth position, the float FCNN's prediction and, given
the integer graph, the int8 prediction marked, and the distances written above it.
output_maps.png: one frame and the FCNN's position, depth and LED maps (float network), drawn
in image pixels; P's colour scale ends at its peak, so that the weaker cells away from the
target, which pull the barycenter (the decoded position), can be seen. The frame is the first in-view one whose LED is on and on the side facing the
camera, so that the LED map has something to show (else the first in-view frame).
The int8 predictions are the integer graph's own decode output, simulated (d2d_drone/accuracy.py int8_run).
"""
from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from d2d_deploy.atomic import atomic_path
from d2d_drone.data import load_dataset
from d2d_drone.data.drone import led_side_in_view
from d2d_deploy.errors import DataError
from d2d_drone.metrics import in_view
from d2d_drone.models import decode_maps, load_checkpoint
from d2d_drone.train import frames_to_input

GRID_ROWS, GRID_COLS = 3, 4
GRID_FRAMES = GRID_ROWS * GRID_COLS
# marker of each position source: (label, matplotlib marker, colour)
MARKS = {"gt": ("ground truth", "o", "lime"), "float": ("float FCNN", "x", "red"),
         "int8": ("int8 graph", "+", "deepskyblue")}


def _mark(ax, key: str, u: float, v: float) -> None:
    label, marker, colour = MARKS[key]
    face = "none" if marker == "o" else colour
    ax.plot(u, v, marker=marker, markersize=11, markeredgewidth=2, markerfacecolor=face, markeredgecolor=colour,
            linestyle="none", label=label)


def _show_frame(ax, image: np.ndarray):
    h, w = image.shape
    shown = ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    return shown


def frames_grid(images: np.ndarray, index: np.ndarray, gt: dict, preds: dict[str, dict], title: str) -> Figure:
    """images [n, H, W] uint8; gt and each of preds {"u", "v" px, "d" m} for those frames."""
    fig = Figure(figsize=(3.0 * GRID_COLS, 3.4 * GRID_ROWS + 0.6), dpi=100)
    axes = fig.subplots(GRID_ROWS, GRID_COLS, squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(images):
            ax.axis("off")
            continue
        _show_frame(ax, images[k])
        _mark(ax, "gt", gt["u"][k], gt["v"][k])
        for key, pred in preds.items():
            _mark(ax, key, pred["u"][k], pred["v"][k])
        dist = " / ".join(f"{pred['d'][k]:.2f}" for pred in preds.values())
        ax.set_title(f"frame {index[k]}: d {gt['d'][k]:.2f} m\npredicted {dist} m", fontsize=9)
        ax.tick_params(labelsize=7)
        if k % GRID_COLS == 0:
            ax.set_ylabel("v (px)", fontsize=8)
        if k // GRID_COLS == GRID_ROWS - 1:
            ax.set_xlabel("u (px)", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(f"{title}\ntarget position: ground truth and predicted; distance: ground truth, "
                 f"predicted ({' / '.join(MARKS[key][0] for key in preds)})", fontsize=10)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


def output_maps(image: np.ndarray, maps: dict, gt: dict, pred: dict, d_max: float, title: str) -> Figure:
    """One frame [H, W] and its maps {"P", "D" (m), "L"} [h, w]; gt/pred {"u", "v", "d", "led"} scalars
    (gt also "led_seen": the LED side faces the camera)."""
    h, w = image.shape
    extent = (-0.5, w - 0.5, h - 0.5, -0.5)  # a map cell covers its 8x8 pixels
    fig = Figure(figsize=(17, 4.4), dpi=100)
    axes = fig.subplots(1, 4)
    fig.colorbar(_show_frame(axes[0], image), ax=axes[0], fraction=0.046, pad=0.04, label="pixel value (0-255)")
    led = "on, facing the camera" if gt["led"] and gt["led_seen"] else ("on, hidden" if gt["led"] else "off")
    axes[0].set_title(f"frame: d {gt['d']:.2f} m, LED {led}", fontsize=10)
    peak = max(float(maps["P"].max()), 1e-6)  # P is drawn up to its peak: the weak background shows
    panels = [("P", f"position map P (peak {peak:.2f})", "P (0 to its peak)", 0.0, peak, "viridis"),
              ("D", f"depth map D, decoded d {pred['d']:.2f} m", "D (m)", 0.0, d_max, "magma"),
              ("L", f"LED map L, decoded LED score {pred['led']:.2f}", "L (0-1)", 0.0, 1.0, "cividis")]
    for ax, (key, name, unit, lo, hi, cmap) in zip(axes[1:], panels):
        shown = ax.imshow(maps[key], cmap=cmap, vmin=lo, vmax=hi, extent=extent, interpolation="nearest")
        fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.04, label=unit)
        ax.set_title(name, fontsize=10)
    for ax in axes:
        _mark(ax, "gt", gt["u"], gt["v"])
        _mark(ax, "float", pred["u"], pred["v"])
        ax.set_xlabel("u (px)")
    axes[0].set_ylabel("v (px)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def _float_outputs(model, images: np.ndarray) -> dict[str, np.ndarray]:
    with torch.no_grad():
        x = frames_to_input(images)
        out = decode_maps(model(x), d_max=model.decode_spec["d_max"], cell_px=model.decode_spec["cell_px"])
    return {k: v.numpy().astype(np.float64) for k, v in out.items()}


def write_pictures(checkpoint: str | Path, data: str | Path, out_dir: str | Path, *, int8_model: str | Path | None = None,
                   split: int | None = None, max_frames: int | None = None) -> list[Path]:
    """Render frames_grid.png and output_maps.png of an FCNN checkpoint on a dataset into out_dir."""
    model = load_checkpoint(checkpoint)
    if model.arch != "fcnn":
        raise DataError(f"checkpoint '{checkpoint}': the frame pictures need the FCNN's maps (arch is '{model.arch}')")
    ds = load_dataset(data, split=split, max_frames=max_frames)
    view = np.flatnonzero(in_view(ds.proj_u, ds.proj_v, ds.image.shape[2], ds.image.shape[1]))
    if view.size == 0:
        raise DataError(f"dataset '{data}': no frame has the target in view")
    shown = view[:GRID_FRAMES]
    gt = {"u": ds.proj_u[shown], "v": ds.proj_v[shown], "d": ds.distance[shown]}
    preds = {"float": _float_outputs(model, ds.image[shown])}
    if int8_model is not None:
        from d2d_deploy.onnx_io import read_onnx
        from d2d_deploy.quant.int_decode import decode_units
        from d2d_drone.accuracy import int8_run

        preds["int8"] = decode_units(int8_run(read_onnx(int8_model), ds.image[shown], progress=False)[0])
    name = f"{model.arch} on {Path(data).name}"
    figures = {"frames_grid.png": frames_grid(ds.image[shown], shown, gt, preds, name)}

    lit = view[(ds.led_status[view] == 1) & led_side_in_view(ds.pose_rel[view, 1])]
    k = int(lit[0]) if lit.size else int(view[0])
    out = _float_outputs(model, ds.image[k:k + 1])
    maps = {key: out[key][0] for key in ("P", "D", "L")}
    pred = {key: float(out[key][0]) for key in ("u", "v", "d", "led")}
    truth = {"u": float(ds.proj_u[k]), "v": float(ds.proj_v[k]), "d": float(ds.distance[k]), "led": int(ds.led_status[k]),
             "led_seen": bool(led_side_in_view(ds.pose_rel[k, 1]))}
    figures["output_maps.png"] = output_maps(ds.image[k], maps, truth, pred, model.decode_spec["d_max"],
                                             f"{name}, frame {k}: the float FCNN's three 20x20 output maps")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with ExitStack() as commit:  # every file is renamed into place only after all are rendered
        for file_name, fig in figures.items():
            fig.savefig(commit.enter_context(atomic_path(out_dir / file_name)))
    return [out_dir / file_name for file_name in figures]
