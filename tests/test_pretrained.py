"""The FCNN shipped in d2d_drone/models/pretrained: small, traceable, and as good as the README says.

The README gives R2 u 0.852, v 0.850, d 0.610 and LED AUC 0.922 (LED side in view) on the
2,000-frame seed-2 test set. Here the checkpoint is scored on a freshly rendered set:
N_FRAMES frames of seed 2 (the same renderer and seed, but other poses, as the draws depend on
the frame count). The goal it must meet is the issue's: R2 >= 0.8 on u and v. Beside it
each figure must lie within TOLERANCE of the README's, a margin chosen from the spread over
seeds 2-6 of N_FRAMES-frame sets, measured when the checkpoint was shipped. R2 is that noisy
because a few frames with a large error dominate it: on 300 frames of seed 2 R2 v is 0.763,
and 0.845 without its 5 worst frames (83-99 px off in v); on 400 frames 0.794. Fewer frames
would test the sample, not the network.
"""
from __future__ import annotations

import hashlib
import json

import pytest
import torch

from d2d_drone.data import render_frames
from d2d_drone.models import count_params, load_checkpoint
from d2d_drone.models.pretrained import FCNN_CHECKPOINT, FCNN_PROVENANCE
from d2d_drone.train import evaluate_dataset

N_FRAMES = 1000
README = {"u": 0.852, "v": 0.850, "d": 0.610, "led_auc_visible": 0.922}  # README, Results: Training
GOAL_R2_UV = 0.8
# seeds 2-6, 1,000 frames each: R2 u 0.810-0.857, v 0.815-0.867, d 0.583-0.635, LED AUC 0.881-0.915
TOLERANCE = {"u": 0.05, "v": 0.05, "d": 0.05, "led_auc_visible": 0.05}


@pytest.fixture(scope="module")
def provenance() -> dict:
    return json.loads(FCNN_PROVENANCE.read_text())


def test_shipped_checkpoint_is_small_and_only_the_model(provenance):
    data = FCNN_CHECKPOINT.read_bytes()
    assert len(data) < 64 * 1024
    assert hashlib.sha256(data).hexdigest() == provenance["sha256"]  # the provenance is this file's
    ckpt = torch.load(FCNN_CHECKPOINT, map_location="cpu", weights_only=True)
    assert sorted(ckpt) == ["arch", "config", "state_dict", "train"]
    assert ckpt["train"] == {"val_frac": 0.0, "seed": 0}  # the training split calibration reads
    model = load_checkpoint(FCNN_CHECKPOINT, expect_arch="fcnn")
    assert count_params(model)["conv_weights"] == 7528


def test_provenance_records_the_training(provenance):
    assert len(provenance["commit"]) >= 7
    assert provenance["train_data"]["frames"] == 8000 and provenance["train_data"]["seed"] == 1
    assert provenance["test_data"]["frames"] == 2000 and provenance["test_data"]["seed"] == 2
    t = provenance["training"]
    assert (t["epochs"], t["batch"], t["lr"], t["seed"], t["n_train"]) == (15, 32, 0.01, 0, 7600)
    assert any(c.startswith("d2d-deploy train --arch fcnn") for c in provenance["commands"])
    for key in ("u", "v", "d"):  # the README's table is the provenance's metrics, rounded
        assert round(provenance["metrics"][key]["r2"], 3) == README[key]
    assert round(provenance["metrics"]["led_auc_visible"], 3) == README["led_auc_visible"]


def test_shipped_fcnn_scores_what_the_readme_says_on_fresh_frames():
    ds = render_frames(N_FRAMES, seed=2, progress=False)
    metrics = evaluate_dataset(load_checkpoint(FCNN_CHECKPOINT), ds)
    assert metrics["u"]["r2"] >= GOAL_R2_UV and metrics["v"]["r2"] >= GOAL_R2_UV, metrics
    for key in ("u", "v", "d"):
        assert abs(metrics[key]["r2"] - README[key]) <= TOLERANCE[key], (key, metrics[key])
    assert abs(metrics["led_auc_visible"] - README["led_auc_visible"]) <= TOLERANCE["led_auc_visible"]
