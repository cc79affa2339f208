"""The frame pictures of `evaluate --plots`: markers where the positions are, files that open.

The toy frames (test_train.toy_dataset) put the target at known (u, v); the marks must sit
there in image pixels (u right, v down), the int8 marks at the integer graph's own decode.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

from cli_runner import run_cli
from d2d_drone import pictures
from d2d_drone.data import save_dataset
from d2d_drone.models import build_model, save_checkpoint
from test_train import toy_dataset


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = tmp_path_factory.mktemp("pictures")
    ds = toy_dataset(16, seed=11)
    save_dataset(ds, root / "toy.h5")
    save_checkpoint(build_model("fcnn"), root / "fcnn.pt")
    subprocess.run([sys.executable, "-m", "d2d_deploy", "quantize", "--checkpoint", str(root / "fcnn.pt"),
                    "--calib", str(root / "toy.h5"), "--quiet", "--out", str(root / "fcnn.q.onnx")],
                   check=True, capture_output=True)
    return root, ds


def marks(ax) -> dict[str, tuple[float, float]]:
    return {line.get_label(): tuple(line.get_xydata()[0]) for line in ax.lines}


def test_grid_marks_ground_truth_and_predictions_at_their_pixels():
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (5, 160, 160), dtype=np.uint8)
    gt = {"u": np.array([10.0, 150, 80, 20, 5]), "v": np.array([140.0, 5, 80, 30, 60]), "d": np.linspace(0.5, 2.5, 5)}
    pred = {"u": gt["u"] + 3, "v": gt["v"] - 2, "d": gt["d"] * 1.1}
    int8 = {"u": gt["u"] - 1, "v": gt["v"] + 1, "d": gt["d"] * 0.9}
    fig = pictures.frames_grid(images, np.array([3, 4, 7, 9, 12]), gt, {"float": pred, "int8": int8}, "toy")
    axes = fig.axes
    for k in range(5):
        got = marks(axes[k])
        assert got["ground truth"] == (gt["u"][k], gt["v"][k])
        assert got["float FCNN"] == (pred["u"][k], pred["v"][k])
        assert got["int8 graph"] == (int8["u"][k], int8["v"][k])
        assert f"d {gt['d'][k]:.2f} m" in axes[k].get_title()
        assert f"{pred['d'][k]:.2f} / {int8['d'][k]:.2f} m" in axes[k].get_title()
        # image pixel (row v, column u) is drawn at data coordinates (u, v): v grows downwards
        assert axes[k].get_images()[0].get_extent() == [-0.5, 159.5, 159.5, -0.5]
    assert all(not ax.get_images() for ax in axes[5:12])  # unused cells stay empty
    assert sorted(t.get_text() for t in fig.legends[0].get_texts()) == ["float FCNN", "ground truth", "int8 graph"]


def test_evaluate_plots_with_int8_writes_the_frame_pictures(toy, monkeypatch, capsys):
    root, ds = toy
    out = root / "plots"
    code, _, err = run_cli(monkeypatch, capsys, "evaluate", "--checkpoint", root / "fcnn.pt", "--data", root / "toy.h5",
                           "--plots", out, "--int8", root / "fcnn.q.onnx")
    assert code == 0, err
    grid, maps = imread(out / "frames_grid.png"), imread(out / "output_maps.png")
    assert grid.shape[:2] == (1080, 1200) and maps.shape[:2] == (440, 1700)
    assert grid.std() > 0.05 and maps.std() > 0.05  # not blank


def test_evaluate_int8_needs_plots(toy, monkeypatch, capsys):
    root, _ = toy
    code, _, err = run_cli(monkeypatch, capsys, "evaluate", "--checkpoint", root / "fcnn.pt", "--data", root / "toy.h5",
                           "--int8", root / "fcnn.q.onnx")
    assert code == 2 and "--int8" in err and "--plots" in err
