"""Quantization-aware training of the task's networks: the `train_qat` hook of d2d_deploy.

`d2d-deploy quantize --qat-epochs E --data train.h5` fine-tunes the fake-quant QuantNet with the
task's own loss (chosen by the network's arch), through d2d_deploy.plugins.
"""
from __future__ import annotations


import numpy as np

from d2d_deploy.errors import DataError, QuantizationError


def train_qat(qnet, data, epochs: int, lr: float, frames: int | None, seed: int, progress: bool,
              checkpoint=None):
    """Fine-tune `qnet` (fake-quant mode) on the frames of `data` (.h5 path or D2DDataset) that the
    checkpoint was trained on (training_split.py; the first `frames` of them); returns the history."""
    from d2d_drone.train import train_model
    from d2d_drone.training_split import training_frames

    arch = getattr(qnet, "arch", None)
    if arch not in ("fcnn", "frontnet"):
        raise QuantizationError("QAT (--qat-epochs) needs an fcnn or frontnet model: its loss is defined by arch")
    if data is None:
        raise DataError("QAT (--qat-epochs) needs training data (--data train.h5)")
    data, rule = training_frames(data, checkpoint)
    if len(data) == 0:
        raise DataError(f"QAT (--qat-epochs): no training frames in the data ({rule})")
    if frames is not None:
        data = data.subset(np.arange(min(frames, len(data))))
    _, history = train_model(arch, data, epochs, model=qnet, lr=lr, seed=seed, progress=progress)
    qnet.eval()
    return history
