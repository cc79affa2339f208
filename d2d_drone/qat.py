"""Quantization-aware training of the task's networks: the `train_qat` hook of d2d_deploy.

`d2d-deploy quantize --qat-epochs E --data train.h5` fine-tunes the fake-quant QuantNet with the
task's own loss (chosen by the network's arch), through d2d_deploy.plugins.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from d2d_deploy.errors import DataError, QuantizationError


def train_qat(qnet, data, epochs: int, lr: float, frames: int | None, seed: int, progress: bool):
    """Fine-tune `qnet` (fake-quant mode) on `data` (.h5 path or D2DDataset); returns the history."""
    from d2d_drone.train import train_model

    arch = getattr(qnet, "arch", None)
    if arch not in ("fcnn", "frontnet"):
        raise QuantizationError("QAT (--qat-epochs) needs an fcnn or frontnet model: its loss is defined by arch")
    if data is None:
        raise DataError("QAT (--qat-epochs) needs training data (--data train.h5)")
    if isinstance(data, (str, Path)):
        from d2d_drone.data import load_dataset

        data = load_dataset(data, split=0, max_frames=frames)
    elif frames is not None:
        data = data.subset(np.arange(min(frames, len(data))))
    _, history = train_model(arch, data, epochs, model=qnet, lr=lr, seed=seed, progress=progress)
    qnet.eval()
    return history
