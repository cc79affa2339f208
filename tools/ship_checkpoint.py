"""Ship a trained FCNN: a small checkpoint plus a provenance file saying where it came from.

    python tools/ship_checkpoint.py --checkpoint fcnn.pt --train-data train.h5 --test-data test.h5 \
        --metrics fcnn_metrics.json --eval-log eval.log --commit 92f45d0 [--time-log train.time] \
        --out d2d_drone/models/pretrained

fcnn.pt keeps only what `load_checkpoint` reads (arch, config, state_dict) and, under "train", the
training split (val_frac, seed) that calibration and QAT read (d2d_drone/training_split.py);
`train` writes no optimizer state, and its per-epoch history moves to the provenance. fcnn.provenance.json holds
the commands, seeds and data sizes, the repository commit, the training arguments and time
(and the CPU time from a `/usr/bin/time -v` log, if given), the metrics (`evaluate --json`)
with the evaluation printout, and the SHA-256 of fcnn.pt. Both files are written atomically.
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
from pathlib import Path

import h5py
import torch

from d2d_deploy.atomic import write_bytes_atomic, write_json_atomic
from d2d_drone.models import load_checkpoint

KEPT = ("arch", "config", "state_dict")
KEPT_TRAIN = ("val_frac", "seed")  # the training split, for training_split.split_of_checkpoint
TIME_FIELDS = {"Elapsed (wall clock) time (h:mm:ss or m:ss)": "wall", "User time (seconds)": "user_s",
               "System time (seconds)": "system_s", "Percent of CPU this job got": "cpu_percent",
               "Maximum resident set size (kbytes)": "max_rss_kb"}


def dataset_facts(path: Path) -> dict:
    with h5py.File(path, "r") as f:
        split = f["split"][()]
        return {"file": path.name, "frames": int(len(split)), "seed": int(f.attrs["seed"]),
                "splits": {name: int((split == k).sum()) for k, name in enumerate(("train", "val", "test"))},
                "generator": str(f.attrs.get("generator", "")), "generator_version": str(f.attrs.get("generator_version", ""))}


def time_facts(path: Path) -> dict:
    """The fields of a `/usr/bin/time -v` report (the log may hold other lines before it)."""
    facts = {}
    for line in path.read_text(errors="replace").replace("\r", "\n").splitlines():
        key, sep, value = line.strip().rpartition(": ")
        if sep and key in TIME_FIELDS:
            facts[TIME_FIELDS[key]] = value.strip()
    return facts


def train_commands(info: dict, train: dict, test: dict) -> list[str]:
    """The d2d-deploy commands that made the checkpoint, from what the files record."""
    aug = info["augment"]
    flags = [] if aug == {"flip": True, "max_shift_px": 8, "max_scale": 0.0} else [f"(augment {aug})"]
    val = f" --val-frac {train['splits']['val'] / train['frames']:g}" if train["splits"]["val"] else ""
    return [f"d2d-deploy synth --n {train['frames']} --seed {train['seed']} --out {train['file']}{val}",
            f"d2d-deploy synth --n {test['frames']} --seed {test['seed']} --out {test['file']}",
            f"d2d-deploy train --arch {info['arch']} --data {train['file']} --epochs {info['epochs']} --batch {info['batch']} "
            f"--lr {info['lr']:g} --seed {info['seed']} --threads {info['threads']} --out fcnn.pt" + "".join(" " + f for f in flags),
            f"d2d-deploy evaluate --checkpoint fcnn.pt --data {test['file']} --json fcnn_metrics.json"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in ("checkpoint", "train-data", "test-data", "metrics", "eval-log", "out"):
        ap.add_argument(f"--{name}", type=Path, required=True)
    ap.add_argument("--commit", required=True, help="repository commit the training ran at")
    ap.add_argument("--time-log", type=Path, help="output of /usr/bin/time -v around `d2d-deploy train`")
    args = ap.parse_args()

    full = torch.load(args.checkpoint, map_location="cpu", weights_only=False)
    info = full["train"]
    buffer = io.BytesIO()
    torch.save({**{k: full[k] for k in KEPT}, "train": {k: info[k] for k in KEPT_TRAIN}}, buffer)
    data = buffer.getvalue()
    train, test = dataset_facts(args.train_data), dataset_facts(args.test_data)
    metrics = json.loads(args.metrics.read_text())["metrics"]
    provenance = {
        "file": "fcnn.pt", "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
        "commit": args.commit, "commands": train_commands(info, train, test),
        "train_data": train, "test_data": test,
        "training": {k: info[k] for k in ("arch", "epochs", "batch", "lr", "seed", "val_frac", "augment", "n_train",
                                          "n_val", "threads", "torch", "final_loss")}
        | {"seconds": round(info["seconds"], 1), "epoch_loss": [round(h["loss"], 4) for h in info["history"]]},
        "metrics": metrics,
        "eval_log": args.eval_log.read_text().splitlines(),
    }
    if args.time_log:
        provenance["training"]["time_v"] = time_facts(args.time_log)
    args.out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(args.out / "fcnn.pt", data)
    write_json_atomic(args.out / "fcnn.provenance.json", provenance)
    shipped = load_checkpoint(args.out / "fcnn.pt", expect_arch=info["arch"])  # it loads as it will be used
    n_params = sum(p.numel() for p in shipped.parameters())
    print(f"wrote {args.out}/fcnn.pt ({len(data):,} B, {n_params:,} parameters) and fcnn.provenance.json")


if __name__ == "__main__":
    main()
