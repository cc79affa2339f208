"""The frames a checkpoint was trained on, for calibration and QAT: train.py's split, reused
(the training_frames hook of d2d_deploy.plugins, and train_qat's data).

`d2d-deploy train` trains on train.split_train_val(ds, val_frac, seed)[0] (split 0 minus a
seeded --val-frac share) and records val_frac and seed in the checkpoint under "train".
Calibration and QAT take their frames from that same set, so no validation frame (split 1,
nor a held-out split-0 frame) is used; the first rows of the file, which calibration used
to take, mix in the split-1 frames. A checkpoint without that record (a
random init, a plain state_dict for --model) gets val_frac 0: the training frames are split 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch


@dataclass(frozen=True)
class TrainingSplit:
    val_frac: float = 0.0
    seed: int = 0
    recorded: bool = False  # read from the checkpoint's "train" record

    def describe(self) -> str:
        rule = f"split 0 minus val_frac {self.val_frac:g} (seed {self.seed}), train.split_train_val"
        return rule + ("" if self.recorded else "; none recorded with the model")


def split_of_checkpoint(checkpoint: str | Path | None) -> TrainingSplit:
    """The training split recorded by `d2d-deploy train` in this checkpoint (or the default)."""
    if checkpoint is None:
        return TrainingSplit()
    ckpt = torch.load(checkpoint, map_location="cpu", weights_only=False)  # load_model read it already
    train = ckpt.get("train") if isinstance(ckpt, dict) else None
    if not isinstance(train, dict) or "val_frac" not in train or "seed" not in train:
        return TrainingSplit()
    return TrainingSplit(float(train["val_frac"]), int(train["seed"]), recorded=True)


def training_frames(data, checkpoint: str | Path | None = None):
    """The training_frames hook: the rows of `data` (.h5 path or D2DDataset) the checkpoint was
    trained on, in file order, and how they were chosen -> (D2DDataset, str). May be empty."""
    from d2d_drone.data import load_dataset
    from d2d_drone.train import split_train_val

    split = split_of_checkpoint(checkpoint)
    ds = load_dataset(data) if isinstance(data, (str, Path)) else data
    return split_train_val(ds, split.val_frac, split.seed)[0], split.describe()
