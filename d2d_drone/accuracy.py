"""Rung 1 of the ladder: the paper's metrics of the float FCNN next to its int8 graphs, like for like.

Every column (the float model, each int8 graph, any further logits such as onnxruntime's QDQ
model) is scored under both decodes, on the same frames:
  integer  the integer graph's decode (ir.py, sim.decode). An int8 graph: its own output,
           the simulator run on the frames. Float logits: put on the head grid of the
           reference graph (the first int8 graph) and decoded by the same sim.decode
           (int_decode.integer_decode), so they get the 8-bit sigmoid table, the logit cap
           near +-6.24 and the zeroed background the integer model gets.
  float    models.decode_maps (exact float sigmoid, the paper's decoding). An int8 graph: of
           its dequantized head maps q * s, which is the pitfall int_decode.HEAD_DECODE_RULE
           names, shown so that its cost is seen.
Differences, each with a paired bootstrap interval over the frames (d2d_drone/bootstrap.py): every
column minus float under the same decode (the quantization's effect), every int8 graph
minus every further column under the same decode, and integer minus float decode for every
column (the decode's effect).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from d2d_drone.bootstrap import DEFAULT_LEVEL, DEFAULT_RESAMPLES, paired_differences
from d2d_deploy.ir import IntGraph
from d2d_deploy.progress import progress_bar
from d2d_deploy.quant.int_decode import decode_layer, decode_units, head_grid, integer_decode

DECODES = {
    "integer": "the integer graph's decode (ir.py: 8-bit sigmoid tables, integer barycenter); float and "
               "further logits first rounded to the reference int8 graph's head grid",
    "float": "models.decode_maps (float sigmoid barycenter); int8 graphs: of their head maps q * s "
             "(the float-sigmoid pitfall, not how the integer model is read)",
}
# the table's metrics: key -> (label, value in paper_metrics)
METRICS = {
    "u_r2": ("R2 u", lambda m: m["u"]["r2"]), "v_r2": ("R2 v", lambda m: m["v"]["r2"]),
    "d_r2": ("R2 d", lambda m: m["d"]["r2"]), "u_pearson": ("Pearson u", lambda m: m["u"]["pearson"]),
    "v_pearson": ("Pearson v", lambda m: m["v"]["pearson"]), "d_pearson": ("Pearson d", lambda m: m["d"]["pearson"]),
    "px_median": ("px error median (px)", lambda m: m["px_error"]["median"]),
    "px_mean": ("px error mean (px)", lambda m: m["px_error"]["mean"]),
    "led_auc_visible": ("LED AUC, LED side in view", lambda m: m.get("led_auc_visible")),
    "led_auc": ("LED AUC, all in-view frames", lambda m: m["led_auc"]),
}


def int8_run(graph: IntGraph, images: np.ndarray, batch: int = 64, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """An FCNN IntGraph (with decode) on uint8 frames [N, H, W] -> (decode output [N, 4], head maps [N, h, w, 3])."""
    from d2d_deploy.quant.api import fit_frames
    from d2d_deploy.sim import simulate

    decode = decode_layer(graph)
    h, w, c = graph.tensor(graph.input).shape
    frames = fit_frames(images, (c, h, w), "evaluation frames")
    outs, maps = [], []
    for i in progress_bar(range(0, len(frames), batch), desc=f"int8 sim {graph.name}", unit="batch", enabled=progress,
                          dynamic_ncols=True, mininterval=1.0):
        values = simulate(graph, frames[i:i + batch])
        outs.append(values[decode.output])
        maps.append(values[decode.inputs[0]])
    return np.concatenate(outs), np.concatenate(maps)


@torch.no_grad()
def float_logits(model, images: np.ndarray, batch: int = 256) -> np.ndarray:
    """The float FCNN's head logits [N, 3, h, w] on uint8 frames [N, H, W]."""
    from d2d_drone.train import frames_to_input

    model.eval()
    return np.concatenate([model(frames_to_input(images[i:i + batch])).numpy() for i in range(0, len(images), batch)])


def float_decode(logits: np.ndarray, d_max: float, cell_px: int) -> dict[str, np.ndarray]:
    """models.decode_maps of logits [N, 3, h, w] -> (u, v, d, led) float64."""
    from d2d_drone.models import decode_maps

    out = decode_maps(torch.from_numpy(np.asarray(logits, np.float32)), d_max=d_max, cell_px=cell_px)
    return {k: out[k].numpy().astype(np.float64) for k in ("u", "v", "d", "led")}


def predictions(float_model, graphs: dict[str, IntGraph], images: np.ndarray, extra_logits: dict[str, np.ndarray],
                progress: bool = True) -> dict[tuple[str, str], dict[str, np.ndarray]]:
    """{(decode, column): (u, v, d, led)} for both decodes and every column (module docstring)."""
    ref = next(iter(graphs.values()))
    layer = decode_layer(ref)
    d_max, cell_px = layer.attrs["d_max_mm"] / 1000.0, int(layer.attrs["cell_px"])
    logits = {"float": float_logits(float_model, images), **extra_logits}
    preds = {}
    for name, graph in graphs.items():
        out, maps = int8_run(graph, images, progress=progress)
        preds["integer", name] = decode_units(out)
        scale = head_grid(graph)[0]
        preds["float", name] = float_decode(maps.transpose(0, 3, 1, 2) * scale, d_max, cell_px)
    for name, lg in logits.items():
        preds["integer", name] = integer_decode(lg, ref)
        preds["float", name] = float_decode(lg, d_max, cell_px)
    order = ["float", *graphs, *extra_logits]
    return {(dec, name): preds[dec, name] for dec in DECODES for name in order}


def difference_pairs(columns: list[str], graphs: list[str]) -> list[tuple[tuple[str, str], tuple[str, str]]]:
    """(a, b) pairs, b - a: column - float and int8 graph - further column per decode; integer - float decode."""
    further = [c for c in columns if c != "float" and c not in graphs]
    pairs = []
    for dec in DECODES:
        pairs += [((dec, "float"), (dec, c)) for c in columns if c != "float"]
        pairs += [((dec, o), (dec, g)) for g in graphs for o in further]
    pairs += [(("float", c), ("integer", c)) for c in columns]
    return pairs


def accuracy_table(float_model, graphs: dict[str, IntGraph], data, max_frames: int | None = None,
                   extra_logits: dict[str, np.ndarray] | None = None, label: str | None = None, progress: bool = True,
                   resamples: int = DEFAULT_RESAMPLES, seed: int = 0, level: float = DEFAULT_LEVEL) -> dict:
    """The like-for-like table as data: {"data", "frames", "n_in_view", "reference_graph", "metrics":
    {key: label}, "decodes": {decode: {"description", "models": {column: paper_metrics}, "table":
    {column: {key: value}}}}, "differences": [...], "bootstrap"}.

    data: a D2DDataset or an .h5 path (all its frames, or the first max_frames);
    extra_logits: further float head logits {name: [N, 3, h, w]} on the same frames (e.g. onnxruntime);
    label: how the data is named in the table (default: its path).
    """
    from d2d_drone.data import load_dataset
    from d2d_drone.metrics import paper_metrics
    from d2d_drone.train import camera_of, ground_truth

    if not graphs:
        raise ValueError("accuracy_table needs at least one int8 graph (the reference of the integer decode)")
    source = label or (str(data) if isinstance(data, (str, Path)) else "the given dataset")
    ds = load_dataset(data, max_frames=max_frames) if isinstance(data, (str, Path)) else data
    if max_frames is not None and len(ds) > max_frames:
        ds = ds.subset(np.arange(max_frames))
    cam = camera_of(ds)
    gt = ground_truth(ds)
    preds = predictions(float_model, graphs, ds.image, extra_logits or {}, progress)

    def metrics(idx):
        return {key: paper_metrics({k: v[idx] for k, v in pred.items()}, {k: np.asarray(v)[idx] for k, v in gt.items()},
                                   cx=cam["cx"], cy=cam["cy"], width=ds.image.shape[2], height=ds.image.shape[1])
                for key, pred in preds.items()}

    def score(idx):
        return {key: {m: get(values) for m, (_, get) in METRICS.items()} for key, values in metrics(idx).items()}

    full = metrics(np.arange(len(ds)))
    columns = list(dict.fromkeys(name for _, name in preds))
    differences = paired_differences(score, len(ds), difference_pairs(columns, list(graphs)), resamples, seed, level)
    for d in differences:
        d["a"], d["b"] = {"decode": d["a"][0], "model": d["a"][1]}, {"decode": d["b"][0], "model": d["b"][1]}
    ref = next(iter(graphs))
    scale, lo, hi = head_grid(graphs[ref])
    return {"data": source, "frames": len(ds), "n_in_view": full["integer", "float"]["n_in_view"],
            "reference_graph": {"name": ref, "head_scale": scale, "head_clamp": [lo, hi]},
            "metrics": {key: label for key, (label, _) in METRICS.items()},
            "decodes": {dec: {"description": text, "models": {n: full[dec, n] for n in columns},
                              "table": {n: {m: get(full[dec, n]) for m, (_, get) in METRICS.items()} for n in columns}}
                        for dec, text in DECODES.items()},
            "differences": differences,
            "bootstrap": {"resamples": resamples, "seed": seed, "level": level, "over": "test frames, with replacement",
                          "interval": "percentile", "paired": True}}
