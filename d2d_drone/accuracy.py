"""Rung 1 of the ladder: the paper's metrics of the float FCNN next to its int8 graphs.

The int8 predictions are the integer graph itself, run by the numpy simulator, including the
integer decode: u = u_q8 / 256 px, v = v_q8 / 256 px, d = d_mm / 1000 m, led = led_u8 / 255.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from d2d_deploy.errors import QuantizationError
from d2d_deploy.ir import IntGraph
from d2d_deploy.progress import progress_bar


def int8_predict(graph: IntGraph, images: np.ndarray, batch: int = 64, progress: bool = True) -> dict[str, np.ndarray]:
    """(u, v, d, led) of an FCNN IntGraph (with decode) on uint8 frames [N, H, W]."""
    from d2d_deploy.quant.api import fit_frames
    from d2d_deploy.sim import simulate

    decode = next((layer for layer in graph.layers if layer.op == "decode"), None)
    if decode is None:
        raise QuantizationError(f"graph '{graph.name}' has no decode layer: accuracy is defined for the FCNN")
    h, w, c = graph.tensor(graph.input).shape
    frames = fit_frames(images, (c, h, w), "evaluation frames")
    parts = []
    for i in progress_bar(range(0, len(frames), batch), desc=f"int8 sim {graph.name}", unit="batch", enabled=progress,
                          dynamic_ncols=True, mininterval=1.0):
        parts.append(simulate(graph, frames[i:i + batch])[decode.output])
    out = np.concatenate(parts).astype(np.float64)
    return {"u": out[:, 0] / 256.0, "v": out[:, 1] / 256.0, "d": out[:, 2] / 1000.0, "led": out[:, 3] / 255.0}


def accuracy_table(float_model, graphs: dict[str, IntGraph], data, max_frames: int | None = None,
                   extra: dict[str, dict] | None = None, label: str | None = None, progress: bool = True) -> dict:
    """{"data", "frames", "models": {"float": paper_metrics, <graph name>: ..., <extra>: ...}}.

    data: a D2DDataset or an .h5 path (all its frames, or the first max_frames);
    extra: further predictions {name: {"u", "v", "d", "led"}} on the same frames;
    label: how the data is named in the table (default: its path).
    """
    from d2d_drone.data import load_dataset
    from d2d_drone.train import camera_of, ground_truth, predict
    from d2d_drone.metrics import paper_metrics

    source = label or (str(data) if isinstance(data, (str, Path)) else "the given dataset")
    ds = load_dataset(data, max_frames=max_frames) if isinstance(data, (str, Path)) else data
    if max_frames is not None and len(ds) > max_frames:
        ds = ds.subset(np.arange(max_frames))
    cam = camera_of(ds)
    gt = ground_truth(ds)

    def metrics(pred):
        return paper_metrics(pred, gt, cx=cam["cx"], cy=cam["cy"], width=ds.image.shape[2], height=ds.image.shape[1])

    models = {"float": metrics(predict(float_model, ds, getattr(float_model, "arch", None)))}
    for name, graph in graphs.items():
        models[name] = metrics(int8_predict(graph, ds.image, progress=progress))
    for name, pred in (extra or {}).items():
        models[name] = metrics(pred)
    return {"data": source, "frames": len(ds), "models": models}
