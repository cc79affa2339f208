"""The training results of the issue: FCNN vs the Frontnet baseline, same data, same budget.

Renders a training set and a test set with another seed, trains both architectures for the
same number of epochs on the same frames, evaluates both on the test set and prints a
markdown table (R2 / Pearson of u, v, d; image-space error vs the dummy "image centre";
LED AUC). Every step is the command a user would type (`d2d-deploy synth | train |
evaluate`, run as subprocesses and echoed). Outputs go to bench/out/ (git-ignored):
train.h5, test.h5, fcnn.pt (used by the quantizer's accuracy table), frontnet.pt,
<arch>.json, plots_<arch>/, train_results.json and train_results.md.

    python bench/train_results.py [--train-frames 8000 --test-frames 2000 --epochs 15 --batch 32
                                   --lr-fcnn 1e-2 --lr-frontnet 1e-3 --threads N --reuse]

Learning rates are per architecture: Frontnet trains at 1e-3, the rate of the original
Frontnet (at the FCNN's 1e-2 it collapsed to predicting the mean). The table adds R2 on the
test frames whose target centre is inside the Frontnet's 96-row crop, where both networks
see the target.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

OUT = Path(__file__).resolve().parent / "out"
# The targets for the FCNN. The LED AUC is scored where the LED side is in view: on all
# in-view frames no predictor can pass about 0.88 (metrics.led_auc_bounds, printed in the table).
GOALS = {"u_r2": 0.80, "v_r2": 0.80, "d_r2": 0.60, "led_auc_visible": 0.85}


def cli() -> list[str]:
    exe = Path(sys.executable).parent / "d2d-deploy"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "d2d_deploy"]


def run(args: list[str]) -> float:
    """Run one d2d-deploy command (echoed as typed); returns its wall time in seconds."""
    print("$ d2d-deploy " + " ".join(args), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cli() + args, check=True)
    return time.perf_counter() - t0


def crop_rows() -> tuple[int, int]:
    """The frame rows the Frontnet baseline sees: [first, last] of its central crop."""
    from d2d_drone.models.frontnet import Frontnet
    net = Frontnet()
    return net.crop_top, net.crop_top + net.config.input_h - 1


def metrics_inside_crop(ckpt: Path, test_h5: Path) -> dict:
    """paper_metrics on the test frames whose target centre lies in the Frontnet's crop rows."""
    from d2d_drone.evaluate import evaluate_checkpoint
    from d2d_drone.metrics import paper_metrics
    report, pred, gt = evaluate_checkpoint(ckpt, test_h5)
    first, last = crop_rows()
    keep = (np.asarray(gt["v"]) >= first - 0.5) & (np.asarray(gt["v"]) < last + 0.5)

    def rows(d):
        return {k: None if v is None else np.asarray(v)[keep] for k, v in d.items()}

    cam = report["camera"]
    return paper_metrics(rows(pred), rows(gt), cx=cam["cx"], cy=cam["cy"], width=cam["width"], height=cam["height"])


def fmt(x, digits=3) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def table(results: dict) -> str:
    archs = list(results)
    rows = [("| metric | " + " | ".join(archs) + " |"), "|---|" + "---|" * len(archs)]

    def row(name, get, digits=3):
        rows.append(f"| {name} | " + " | ".join(fmt(get(results[a]["metrics"]), digits) for a in archs) + " |")

    for k, unit in (("u", "px"), ("v", "px"), ("d", "m")):
        row(f"R2 {k} ({unit})", lambda m, k=k: m[k]["r2"])
        row(f"Pearson {k}", lambda m, k=k: m[k]["pearson"])
    row("px error median (px)", lambda m: m["px_error"]["median"], 2)
    row("px error mean (px)", lambda m: m["px_error"]["mean"], 2)
    row("dummy (image centre) median (px)", lambda m: m["px_error"]["dummy_median"], 2)
    row("dummy (image centre) mean (px)", lambda m: m["px_error"]["dummy_mean"], 2)
    first, last = crop_rows()
    for k in ("u", "v", "d"):
        rows.append(f"| R2 {k}, target centre in rows {first}-{last} (Frontnet's input) | "
                    + " | ".join(fmt(results[a]["inside_crop"][k]["r2"]) for a in archs) + " |")
    row("LED AUC, LED side in view (target below the observer)", lambda m: m.get("led_auc_visible"))
    row("LED AUC, all in-view frames", lambda m: m["led_auc"])
    row("LED AUC bound, all in-view frames: any predictor",
        lambda m: None if m["led_auc"] is None else m["led_auc_bounds"]["any"])
    row("LED AUC bound, all in-view frames: side-blind predictor",
        lambda m: None if m["led_auc"] is None else m["led_auc_bounds"]["side_blind"])
    rows.append("| training time (s) | " + " | ".join(f"{results[a]['train_seconds']:.0f}" for a in archs) + " |")
    rows.append("| epochs x train frames | " + " | ".join(f"{results[a]['epochs']} x {results[a]['n_train']}"
                                                         for a in archs) + " |")
    rows.append("| batch, Adam lr | " + " | ".join(f"{results[a]['batch']}, {results[a]['lr']:g}" for a in archs) + " |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train-frames", type=int, default=8000)
    ap.add_argument("--test-frames", type=int, default=2000)
    ap.add_argument("--epochs", type=int, default=15, help="the same for both architectures")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr-fcnn", type=float, default=1e-2)
    ap.add_argument("--lr-frontnet", type=float, default=1e-3)
    ap.add_argument("--threads", type=int, default=None, help="torch threads for training (default: all)")
    ap.add_argument("--train-seed", type=int, default=1)
    ap.add_argument("--test-seed", type=int, default=2)
    ap.add_argument("--archs", default="fcnn,frontnet")
    ap.add_argument("--reuse", action="store_true", help="keep existing data files and checkpoints")
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    train_h5, test_h5 = OUT / "train.h5", OUT / "test.h5"
    if not (args.reuse and train_h5.exists()):
        run(["synth", "--n", str(args.train_frames), "--seed", str(args.train_seed), "--out", str(train_h5),
             "--val-frac", "0.05"])
    if not (args.reuse and test_h5.exists()):
        run(["synth", "--n", str(args.test_frames), "--seed", str(args.test_seed), "--out", str(test_h5)])
    results = {}
    lr = {"fcnn": args.lr_fcnn, "frontnet": args.lr_frontnet}
    for arch in args.archs.split(","):
        ckpt, report = OUT / f"{arch}.pt", OUT / f"{arch}.json"
        if not (args.reuse and ckpt.exists()):
            run(["train", "--arch", arch, "--data", str(train_h5), "--epochs", str(args.epochs), "--out", str(ckpt),
                 "--batch", str(args.batch), "--lr", str(lr[arch]), "--seed", "0"]
                + (["--threads", str(args.threads)] if args.threads else []))
        plots = OUT / f"plots_{arch}"
        shutil.rmtree(plots, ignore_errors=True)
        run(["evaluate", "--checkpoint", str(ckpt), "--data", str(test_h5), "--json", str(report),
             "--plots", str(plots)])
        info = torch.load(ckpt, map_location="cpu", weights_only=False)["train"]
        results[arch] = {"metrics": json.loads(report.read_text())["metrics"],
                         "inside_crop": metrics_inside_crop(ckpt, test_h5), "train_seconds": info["seconds"],
                         "epochs": info["epochs"], "n_train": info["n_train"], "threads": info["threads"],
                         "batch": info["batch"], "lr": info["lr"]}
    previous = OUT / "train_results.json"
    if previous.exists():  # archs not rerun by this invocation keep their last results: one table for all
        kept = json.loads(previous.read_text()).get("results", {})
        results = {**{a: r for a, r in kept.items() if a not in results and "inside_crop" in r}, **results}
    fcnn = results.get("fcnn", {}).get("metrics")
    goals = None
    if fcnn:
        values = {"u_r2": fcnn["u"]["r2"], "v_r2": fcnn["v"]["r2"], "d_r2": fcnn["d"]["r2"],
                  "led_auc_visible": fcnn["led_auc_visible"]}
        goals = {k: {"goal": g, "value": values[k], "met": values[k] is not None and values[k] >= g}
                 for k, g in GOALS.items()}
    summary = {"train_frames": args.train_frames, "test_frames": args.test_frames, "train_seed": args.train_seed,
               "test_seed": args.test_seed, "epochs": args.epochs, "batch": args.batch, "lr": lr,
               "results": results, "fcnn_goals": goals}
    from d2d_drone.evaluate import write_json
    write_json(summary, OUT / "train_results.json")
    text = (f"Test set: {args.test_frames} frames rendered with seed {args.test_seed}; training set: "
            f"{args.train_frames} frames, seed {args.train_seed} (5% val); both trained {args.epochs} epochs, batch "
            f"{args.batch}, Adam cosine-decayed from lr {lr['fcnn']} (FCNN) / {lr['frontnet']} (Frontnet). Metrics on in-view frames.\n\n" + table(results))
    if goals:
        text += "\n\nFCNN goals: " + ", ".join(f"{k} {fmt(v['value'])} (>= {v['goal']}: {'met' if v['met'] else 'NOT met'})"
                                                for k, v in goals.items())
    (OUT / "train_results.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
