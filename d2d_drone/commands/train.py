"""`d2d-deploy train`: train the FCNN or the Frontnet baseline on an HDF5 dataset -> checkpoint.

Training frames are split 0 of the file; validation frames are split 1 plus `--val-frac` of
split 0 (seeded); split 2 is never touched. The checkpoint carries the training arguments,
the per-epoch history and the final loss under "train"; it is written via temp file + rename.
"""
from __future__ import annotations

import time
from pathlib import Path

import click
import torch

from d2d_deploy.atomic import atomic_path, check_writable
from d2d_deploy.errors import DataError
from d2d_drone.data import load_dataset
from d2d_drone.evaluate import nan_to_null
from d2d_drone.models import ARCHS, build_model, load_checkpoint, save_checkpoint
from d2d_drone.train import Augment, split_train_val, train_model


@click.command()
@click.option("--arch", type=click.Choice(sorted(ARCHS)), required=True)
@click.option("--data", "data_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="HDF5 dataset (d2d-deploy synth, or any file with the same schema).")
@click.option("--epochs", type=click.IntRange(min=1), required=True)
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Checkpoint to write (.pt).")
@click.option("--batch", type=click.IntRange(min=1), default=64, show_default=True)
@click.option("--lr", type=click.FloatRange(min=0, min_open=True), default=1e-3, show_default=True,
              help="Adam learning rate at the start (cosine-decayed to lr/20).")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--max-frames", type=click.IntRange(min=1), default=None, help="Read only the first N frames of the file.")
@click.option("--val-frac", type=click.FloatRange(0, 1, max_open=True), default=0.0, show_default=True,
              help="Fraction of the split-0 frames held out for validation (besides split 1).")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="torch threads (default: all cores).")
@click.option("--init", "init_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Start from this checkpoint (same --arch) instead of a random init.")
@click.option("--width", type=float, default=None, help="FCNN width multiplier (new models only).")
@click.option("--flip/--no-flip", default=True, show_default=True, help="Horizontal-flip augmentation.")
@click.option("--shift", type=click.IntRange(min=0), default=8, show_default=True,
              help="Max translation augmentation, pixels.")
@click.option("--scale", type=click.FloatRange(0, 0.5), default=0.0, show_default=True,
              help="Max scale augmentation (0.1 = +-10%); 0 = off.")
def train(arch, data_path, epochs, out_path, batch, lr, seed, max_frames, val_frac, threads, init_path,
          width, flip, shift, scale) -> None:
    """Train a model; prints the loss (and validation metrics) per epoch."""
    if width is not None and (arch != "fcnn" or init_path is not None):
        raise click.UsageError("--width applies to a new --arch fcnn model only")
    check_writable(out_path, "--out")
    if width is not None:
        build_model(arch, {"width": width})  # validates --width before the data is read
    model = load_checkpoint(init_path, expect_arch=arch).train() if init_path is not None else None
    ds = load_dataset(data_path, max_frames=max_frames)
    train_ds, val_ds = split_train_val(ds, val_frac, seed)
    if len(train_ds) == 0:
        raise DataError(f"dataset '{data_path}': no training frames (split 0)")
    augment = Augment(flip=flip, max_shift_px=shift, max_scale=scale)
    click.echo(f"training {arch} on {len(train_ds)} frames, validating on {len(val_ds) if val_ds else 0} frames, "
               f"{epochs} epochs, batch {batch}", err=True)
    t0 = time.perf_counter()
    model, history = train_model(arch, train_ds, epochs, model=model, lr=lr, batch=batch, seed=seed,
                                 augment=augment, val=val_ds, threads=threads,
                                 config={"width": width} if width is not None else None)
    seconds = time.perf_counter() - t0
    info = {"arch": arch, "data": str(data_path), "epochs": epochs, "batch": batch, "lr": lr, "seed": seed,
            "max_frames": max_frames, "val_frac": val_frac, "init": str(init_path) if init_path else None,
            "augment": augment.to_dict(), "n_train": len(train_ds), "n_val": len(val_ds) if val_ds else 0,
            "final_loss": history[-1]["loss"], "seconds": seconds, "threads": torch.get_num_threads(),
            "torch": torch.__version__, "history": nan_to_null(history)}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:
        save_checkpoint(model, tmp, extra={"train": info})
    click.echo(f"wrote {out_path}: final loss {info['final_loss']:.4f}, {seconds:.1f} s", err=True)
