"""`d2d-deploy synth --n N --seed S --out F.h5`: render a synthetic drone-to-drone dataset.

Frames come from d2d_drone.data.render_frames; the split field is a seeded shuffle with
the given val/test fractions (all train by default). The file is written atomically. The
summary is built as data (printed with --json) and rendered as text.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import click

from d2d_deploy.atomic import check_writable
from d2d_drone.data import SPLIT_NAMES, assign_split, render_frames, save_dataset
from d2d_drone.data.drone import led_side_in_view


def summarize(ds, path: Path, seconds: float) -> dict:
    in_frame = ds.camera.in_frame(ds.proj_u, ds.proj_v)
    return {
        "path": str(path), "frames": len(ds), "seed": ds.attrs["seed"],
        "splits": {name: int((ds.split == k).sum()) for k, name in SPLIT_NAMES.items()},
        "bytes": path.stat().st_size, "seconds": round(seconds, 3),
        "frames_per_s": round(len(ds) / seconds, 1) if seconds > 0 else None,
        "out_of_frame_frac": round(float(1 - in_frame.mean()), 4),
        "led_on_frac": round(float(ds.led_status.mean()), 4),
        "led_visible_frac": round(float(((ds.led_status == 1) & led_side_in_view(ds.pose_rel[:, 1])).mean()), 4),
        "distance_m": [round(float(ds.distance.min()), 3), round(float(ds.distance.max()), 3)],
    }


@click.command()
@click.option("--n", "n_frames", type=int, required=True, help="Number of frames to render.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the whole dataset.")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True, help="Output HDF5 file.")
@click.option("--val-frac", type=float, default=0.0, show_default=True, help="Share of frames in split 1 (val).")
@click.option("--test-frac", type=float, default=0.0, show_default=True, help="Share of frames in split 2 (test).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def synth(n_frames: int, seed: int, out: Path, val_frac: float, test_frac: float, as_json: bool) -> None:
    """Render N synthetic frames of a peer nano-drone seen by the observer's camera."""
    if n_frames < 1:
        raise click.BadParameter(f"{n_frames} frames: must be >= 1", param_hint="--n")
    for name, frac in (("--val-frac", val_frac), ("--test-frac", test_frac)):
        if not 0.0 <= frac <= 1.0:
            raise click.BadParameter(f"{frac}: must be in [0, 1]", param_hint=name)
    if val_frac + test_frac > 1.0:
        raise click.BadParameter(f"val {val_frac} + test {test_frac} > 1", param_hint="--val-frac/--test-frac")
    check_writable(out, "--out")
    start = time.perf_counter()
    ds = render_frames(n_frames, seed)
    seconds = time.perf_counter() - start
    ds.split = assign_split(n_frames, seed, val_frac, test_frac)
    ds.attrs.update(val_frac=float(val_frac), test_frac=float(test_frac))
    save_dataset(ds, out)
    summary = summarize(ds, out, seconds)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    splits = ", ".join(f"{k} {v}" for k, v in summary["splits"].items())
    click.echo(f"wrote {summary['path']}: {summary['frames']} frames ({splits}), "
               f"{summary['bytes'] / 1e6:.1f} MB, {summary['seconds']:.1f} s ({summary['frames_per_s']} frames/s)")
    click.echo(f"distance {summary['distance_m'][0]:.2f}-{summary['distance_m'][1]:.2f} m, "
               f"out of frame {100 * summary['out_of_frame_frac']:.1f}%, LED on {100 * summary['led_on_frac']:.1f}%, "
               f"LED visible {100 * summary['led_visible_frac']:.1f}%")
