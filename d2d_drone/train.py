"""Training of the FCNN (and of the Frontnet baseline) on a D2DDataset, and the shared `predict`.

The network sees a frame as uint8 / 255, [N, 1, H, W] (Frontnet: its central crop).
Augmentation, per frame (`Augment`): horizontal flip with probability 1/2, an integer
translation of up to `max_shift_px` pixels, optionally a scale about the image centre; the
labels follow the image exactly in pixels (u -> W-1-u for the flip; a small image shift is
what a small camera rotation does), the distance is divided by the scale (a frame magnified
s times looks like the target at d / s) and the yaw is negated by the flip.
FCNN loss (`fcnn_loss`), as in the paper: binary cross-entropy of sigmoid(P) against the GT
position map, plus the depth (squared error, m^2) and LED (BCE) errors weighted by the GT
position map (so they count only where the target is). Frontnet loss (`frontnet_loss`): its
(x, y, z) output projected to (u, v, d) as in evaluation, and the squared errors of u, v, d and
yaw each divided by that label's variance over the training set (the mean of 1 - R2 terms).
An MSE on raw (x, y, z, yaw) in metres and radians left it at the mean predictor for 15
epochs: the yaw of a near-symmetric X-frame, mostly unobservable, is 83 % of that loss.
Optimizer: Adam with a cosine-decayed learning rate (to lr / 20 at the last step).
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from d2d_drone.data import D2DDataset, gt_maps
from d2d_drone.data.drone import led_side_in_view
from d2d_deploy.errors import DataError
from d2d_drone.metrics import paper_metrics
from d2d_drone.models import build_model, decode_maps, project_pose
from d2d_drone.models.fcnn import FCNNConfig
from d2d_deploy.progress import progress_bar

GT_RADIUS_PX = 4.0  # soft-disc radius of the GT position map, pixels at 160 px
LR_FINAL_FRACTION = 0.05


@dataclass
class Augment:
    flip: bool = True  # horizontal flip with probability 1/2
    max_shift_px: int = 8  # integer translation, uniform in [-max_shift_px, max_shift_px], each axis
    max_scale: float = 0.0  # scale uniform in [1 - max_scale, 1 + max_scale]; 0 = off (no resampling blur)

    def to_dict(self) -> dict:
        return asdict(self)


def frames_to_input(images: np.ndarray) -> torch.Tensor:
    """uint8 [N, H, W] -> float32 [N, 1, H, W] in [0, 1] (frame / 255)."""
    return torch.from_numpy(np.ascontiguousarray(images)).float().div_(255.0).unsqueeze(1)


def camera_of(ds: D2DDataset) -> dict:
    a = ds.attrs
    return {"fx": float(a.get("fx", 145.0)), "fy": float(a.get("fy", 145.0)),
            "cx": float(a.get("cx", 80.0)), "cy": float(a.get("cy", 80.0))}


def labels_of(ds: D2DDataset) -> dict[str, np.ndarray]:
    return {"u": ds.proj_u.astype(np.float64), "v": ds.proj_v.astype(np.float64),
            "d": ds.distance.astype(np.float64), "yaw": ds.pose_rel[:, 3].astype(np.float64),
            "led": ds.led_status.astype(np.float64)}


def augment_batch(x: torch.Tensor, lab: dict[str, np.ndarray], rng: np.random.Generator,
                  aug: Augment) -> tuple[torch.Tensor, dict[str, np.ndarray]]:
    """Flip / shift / scale a batch [B, 1, H, W] and its labels (u, v, d, yaw, led) consistently."""
    b, _, h, w = x.shape
    sign = np.where(rng.random(b) < 0.5, -1.0, 1.0) if aug.flip else np.ones(b)
    shift = rng.integers(-aug.max_shift_px, aug.max_shift_px + 1, size=(b, 2)).astype(np.float64)
    scale = rng.uniform(1 - aug.max_scale, 1 + aug.max_scale, b) if aug.max_scale > 0 else np.ones(b)
    cu, cv = (w - 1) / 2.0, (h - 1) / 2.0  # flip and scale about the image centre (pixel centres 0..W-1)
    # Output pixel p' = c + s * sign * (p - c) + t, border pixels replicated outside the frame.
    if aug.max_scale > 0:  # resample: affine_grid wants the inverse map, in [-1, 1] units
        theta = np.zeros((b, 2, 3))
        theta[:, 0, 0] = sign / scale
        theta[:, 0, 2] = -sign * shift[:, 0] / cu / scale
        theta[:, 1, 1] = 1.0 / scale
        theta[:, 1, 2] = -shift[:, 1] / cv / scale
        grid = F.affine_grid(torch.from_numpy(theta).float(), list(x.shape), align_corners=True)
        x = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=True)
    else:  # integer flip + shift: an exact gather of pixels, no interpolation
        cols = np.arange(w)[None, :] - shift[:, :1].astype(np.int64)
        cols = np.where(sign[:, None] < 0, w - 1 - cols, cols).clip(0, w - 1)
        rows = (np.arange(h)[None, :] - shift[:, 1:].astype(np.int64)).clip(0, h - 1)
        x = x[torch.arange(b)[:, None, None], 0, torch.from_numpy(rows)[:, :, None],
              torch.from_numpy(cols)[:, None, :]].unsqueeze(1)
    out = dict(lab)
    out["u"] = cu + scale * sign * (lab["u"] - cu) + shift[:, 0]
    out["v"] = cv + scale * (lab["v"] - cv) + shift[:, 1]
    out["d"] = lab["d"] / scale
    out["yaw"] = sign * lab["yaw"]
    return x, out


def fcnn_loss_terms(logits: torch.Tensor, target_maps: torch.Tensor, d_max: float = FCNNConfig.d_max) -> dict:
    """The three FCNN loss terms: position BCE, depth squared error (m^2), LED BCE.

    The position BCE is summed over the map's cells and averaged over frames: a mean over
    the cells would give the one or two target cells of a frame 1/400 of the weight of
    the LED term, and the map would stay flat for epochs. Depth and LED are averaged over
    the target's cells, weighted by the GT position map.
    """
    pos_t, depth_t, led_t = target_maps[:, 0], target_maps[:, 1], target_maps[:, 2]
    position = F.binary_cross_entropy_with_logits(logits[:, 0], pos_t, reduction="sum") / logits.shape[0]
    weight_sum = pos_t.sum().clamp_min(1e-6)  # frames without a target contribute no depth/LED term
    depth = (pos_t * (torch.sigmoid(logits[:, 1]) * d_max - depth_t) ** 2).sum() / weight_sum
    led = (pos_t * F.binary_cross_entropy_with_logits(logits[:, 2], led_t, reduction="none")).sum() / weight_sum
    return {"position": position, "depth": depth, "led": led}


def fcnn_loss(logits: torch.Tensor, target_maps: torch.Tensor, d_max: float = FCNNConfig.d_max) -> torch.Tensor:
    """Sum of the three terms of `fcnn_loss_terms`: logits and target maps [N, 3, h, w]."""
    return sum(fcnn_loss_terms(logits, target_maps, d_max).values())


def frontnet_loss(pose: torch.Tensor, lab: dict, label_var: dict, cam: dict) -> torch.Tensor:
    """Frontnet output [N, 4] (x, y, z m, yaw rad) against the labels (u, v px, d m, yaw rad).

    Mean over the four outputs of squared error / label variance (`label_var`: the training
    set's variance of "u", "v", "d", "yaw"): predicting the training mean scores about 1.
    """
    u, v, d = project_pose(pose, **cam)
    terms = [(pred - torch.from_numpy(lab[k]).to(pred.dtype)) ** 2 / label_var[k]
             for k, pred in (("u", u), ("v", v), ("d", d), ("yaw", pose[:, 3]))]
    return torch.stack(terms, 1).mean()


def _d_max_of(model: nn.Module, d_max: float | None) -> float:
    if d_max is not None:
        return float(d_max)
    return float(getattr(model, "decode_spec", {}).get("d_max", FCNNConfig.d_max))


def _check_frame_size(model: nn.Module, ds: D2DDataset, arch: str) -> None:
    if arch == "frontnet":
        expected = model.config.frame_size
    elif hasattr(model, "input_shape"):
        expected = model.input_shape[-1]
    else:  # a wrapped model (e.g. fake-quant) without a declared input: its forward will tell
        return
    if ds.image.shape[1:] != (expected, expected):
        raise DataError(f"dataset frames are {ds.image.shape[2]}x{ds.image.shape[1]} px, "
                        f"the {arch} model expects {expected}x{expected} px")


def _arch_of(model: nn.Module, arch: str | None) -> str:
    arch = arch or getattr(model, "arch", None)
    if arch not in ("fcnn", "frontnet"):
        raise ValueError(f"cannot tell the architecture of {type(model).__name__}: pass arch='fcnn' or 'frontnet'")
    return arch


@torch.no_grad()
def predict(model: nn.Module, dataset: D2DDataset, arch: str | None = None, *, batch: int = 256,
            d_max: float | None = None) -> dict[str, np.ndarray | None]:
    """Run a float (or fake-quant) model on every frame -> {"u", "v" (px), "d" (m), "led" (score)}.

    FCNN: the paper's decoding of the three maps (decode_maps). Frontnet: its (x, y, z) pose
    projected with the dataset's camera; it has no LED output ("led" is None).
    """
    arch = _arch_of(model, arch)
    _check_frame_size(model, dataset, arch)
    was_training = model.training
    model.eval()
    cam = camera_of(dataset)
    parts: dict[str, list] = {"u": [], "v": [], "d": [], "led": []}
    for start in range(0, len(dataset), batch):
        x = frames_to_input(dataset.image[start : start + batch])
        if arch == "fcnn":
            logits = model(x)
            out = decode_maps(logits, d_max=_d_max_of(model, d_max), cell_px=x.shape[-1] // logits.shape[-1])
            parts["led"].append(out["led"].numpy())
        else:
            out = dict(zip(("u", "v", "d"), project_pose(model(model.crop(x)), **cam)))
        for k in ("u", "v", "d"):
            parts[k].append(out[k].numpy())
    model.train(was_training)
    pred = {k: np.concatenate(v).astype(np.float64) if v else np.zeros(0) for k, v in parts.items()}
    if arch != "fcnn":
        pred["led"] = None
    return pred


def ground_truth(ds: D2DDataset) -> dict[str, np.ndarray]:
    """The paper_metrics ground truth of a dataset, with the frames whose LED side is in view."""
    return {"u": ds.proj_u, "v": ds.proj_v, "d": ds.distance, "led_status": ds.led_status,
            "led_visible": led_side_in_view(ds.pose_rel[:, 1])}


def evaluate_dataset(model: nn.Module, dataset: D2DDataset, arch: str | None = None) -> dict:
    """paper_metrics of `predict` on a dataset, with its camera and frame size."""
    cam = camera_of(dataset)
    return paper_metrics(predict(model, dataset, arch), ground_truth(dataset), cx=cam["cx"], cy=cam["cy"],
                         width=dataset.image.shape[2], height=dataset.image.shape[1])


def _batch_loss(model: nn.Module, arch: str, x: torch.Tensor, lab: dict, cam: dict, d_max: float,
                label_var: dict) -> tuple:
    if arch == "fcnn":
        maps = gt_maps(lab["u"].astype(np.float32), lab["v"].astype(np.float32), lab["d"].astype(np.float32),
                       lab["led"].astype(np.uint8), image_size=x.shape[-1], map_size=x.shape[-1] // 8,
                       radius_px=GT_RADIUS_PX * x.shape[-1] / 160)
        terms = fcnn_loss_terms(model(x), torch.from_numpy(maps), d_max)
        return sum(terms.values()), {k: v.item() for k, v in terms.items()}
    loss = frontnet_loss(model(model.crop(x)), lab, label_var, cam)
    return loss, {"pose": loss.item()}


@torch.no_grad()
def _init_head_bias(model: nn.Module, ds: D2DDataset, max_frames: int = 2000) -> None:
    """Start the FCNN head at the data's prior (logit of the mean GT value of each map).

    With a zero bias every background cell starts at sigmoid 0.5, and Adam moves a bias by
    about lr per step, so the background of the position map would take thousands of steps
    to fall to the ~1e-3 the barycenter decoding needs (the prior-probability init of
    RetinaNet, for the same reason).
    """
    n = min(len(ds), max_frames)
    maps = gt_maps(ds.proj_u[:n], ds.proj_v[:n], ds.distance[:n], ds.led_status[:n], image_size=ds.image.shape[-1],
                   map_size=ds.image.shape[-1] // 8, radius_px=GT_RADIUS_PX * ds.image.shape[-1] / 160)
    pos = maps[:, 0]
    weight = max(float(pos.sum()), 1e-6)
    priors = [float(pos.mean()),
              float((pos * maps[:, 1]).sum()) / weight / _d_max_of(model, None),
              float((pos * maps[:, 2]).sum()) / weight]
    p = torch.tensor(priors).clamp(1e-4, 1 - 1e-4)
    model.head.bias.copy_(torch.log(p / (1 - p)))


def train_model(arch: str, dataset: D2DDataset, epochs: int, *, model: nn.Module | None = None,
                lr: float = 1e-3, batch: int = 64, seed: int = 0, augment: Augment | None = None,
                val: D2DDataset | None = None, config: dict | None = None, threads: int | None = None,
                d_max: float | None = None, progress: bool = True) -> tuple[nn.Module, list[dict]]:
    """Train (or, with `model`, fine-tune that module in place) on every frame of `dataset`.

    Reproducible for a seed: torch.manual_seed(seed) before building the model, and one
    numpy generator for the frame order and the augmentation. `threads` sets
    torch.set_num_threads (default: leave torch's choice, all cores). Returns the model in
    eval mode and the history: one dict per epoch {"epoch", "loss", "terms", "val", "seconds"}
    ("loss" is the mean training loss over the epoch's frames, augmented; "val" the
    paper_metrics on `val`, or None).
    """
    if threads:
        torch.set_num_threads(threads)
    if len(dataset) == 0:
        raise DataError("no training frames (split 0) in the dataset")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    if model is None:
        model = build_model(arch, config)
        if arch == "fcnn":
            _init_head_bias(model, dataset)
        else:  # start at the mean depth: the projection divides by z
            with torch.no_grad():
                model.fc.bias[2] = float(np.mean(dataset.pose_rel[:, 2]))
    _check_frame_size(model, dataset, arch)
    augment = augment if augment is not None else Augment()
    d_max = _d_max_of(model, d_max)
    cam = camera_of(dataset)
    labels = labels_of(dataset)
    label_var = {k: max(float(np.var(labels[k])), 1e-6) for k in ("u", "v", "d", "yaw")}
    steps_per_epoch = -(-len(dataset) // batch)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, epochs * steps_per_epoch),
                                                          eta_min=lr * LR_FINAL_FRACTION)
    history: list[dict] = []
    bar = progress_bar(total=epochs * steps_per_epoch, desc=f"train {arch}", unit="batch", enabled=progress,
                       dynamic_ncols=True, mininterval=2.0)
    for epoch in range(1, epochs + 1):
        t0 = time.perf_counter()
        model.train()
        order = rng.permutation(len(dataset))
        bar.set_description(f"train {arch} epoch {epoch}/{epochs}", refresh=False)
        loss_sum, term_sums = 0.0, {}
        for start in range(0, len(order), batch):
            idx = np.sort(order[start : start + batch])  # sorted: contiguous-ish reads, same frames
            x, lab = augment_batch(frames_to_input(dataset.image[idx]), {k: v[idx] for k, v in labels.items()},
                                   rng, augment)
            loss, terms = _batch_loss(model, arch, x, lab, cam, d_max, label_var)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            loss_sum += loss.item() * len(idx)
            for k, v in terms.items():
                term_sums[k] = term_sums.get(k, 0.0) + v * len(idx)
            bar.set_postfix(loss=f"{loss.item():.4f}", refresh=False)
            bar.update(1)
        entry = {"epoch": epoch, "loss": loss_sum / len(dataset),
                 "terms": {k: v / len(dataset) for k, v in term_sums.items()}, "val": None}
        if val is not None and len(val):
            entry["val"] = evaluate_dataset(model, val, arch)
        entry["seconds"] = time.perf_counter() - t0
        history.append(entry)
        if progress:
            bar.write(_epoch_line(entry), file=bar.fp)
    bar.close()
    return model.eval(), history


def _epoch_line(entry: dict) -> str:
    line = f"epoch {entry['epoch']}: loss {entry['loss']:.4f} ({entry['seconds']:.1f} s)"
    m = entry["val"]
    if m:
        line += (f", val R2 u {m['u']['r2']:.3f} v {m['v']['r2']:.3f} d {m['d']['r2']:.3f},"
                 f" px error median {m['px_error']['median']:.1f} px")
        if m.get("led_auc_visible") is not None:
            line += f", LED AUC {m['led_auc_visible']:.3f} (LED side in view)"
    return line


def split_train_val(ds: D2DDataset, val_frac: float = 0.0, seed: int = 0) -> tuple[D2DDataset, D2DDataset | None]:
    """Training frames = split 0; validation = split 1 plus a seeded fraction `val_frac` of split 0.

    Split-2 (test) frames are never used.
    """
    train_idx = np.flatnonzero(ds.split == 0)
    val_idx = np.flatnonzero(ds.split == 1)
    if val_frac > 0:
        held = np.random.default_rng(seed).permutation(train_idx)[: int(round(val_frac * len(train_idx)))]
        train_idx = np.setdiff1d(train_idx, held)
        val_idx = np.union1d(val_idx, held)
    return ds.subset(train_idx), (ds.subset(val_idx) if len(val_idx) else None)
