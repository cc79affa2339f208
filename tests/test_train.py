"""Training, augmentation, loss, checkpoints and the train/evaluate CLI, on tiny toy datasets.

The toy frames are drawn here (a dark disc whose radius shrinks with distance, a bright dot
for the LED), independent of the renderer, so these tests check the training code only.
"""
import json
import math

import numpy as np
import pytest
import torch

from d2d_drone.data import D2DDataset, save_dataset
from d2d_drone.models import build_model, load_checkpoint, save_checkpoint
from d2d_drone.models.frontnet import MIN_DEPTH
from d2d_drone.train import (Augment, augment_batch, fcnn_loss, fcnn_loss_terms, frames_to_input,
                              frontnet_loss, predict, split_train_val, train_model)
from cli_runner import run_cli

FX = FY = 145.0
CX = CY = 80.0


def toy_dataset(n: int, seed: int) -> D2DDataset:
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.5, 2.0, n)
    x = rng.uniform(-0.35, 0.35, n) * z
    y = rng.uniform(-0.35, 0.35, n) * z
    u, v = FX * x / z + CX, FY * y / z + CY
    led = rng.integers(0, 2, n)
    rows, cols = np.mgrid[0:160, 0:160]
    img = rng.normal(150, 12, (n, 160, 160))
    for i in range(n):
        r2 = (cols - u[i]) ** 2 + (rows - v[i]) ** 2
        img[i][r2 < (12 / z[i]) ** 2] = 30
        if led[i]:
            img[i][r2 < 4] = 255
    return D2DDataset(image=np.clip(img, 0, 255).astype(np.uint8), proj_u=u.astype(np.float32),
                      proj_v=v.astype(np.float32), distance=np.sqrt(x * x + y * y + z * z).astype(np.float32),
                      pose_rel=np.stack([x, y, z, rng.uniform(-3, 3, n)], 1).astype(np.float32),
                      led_status=led.astype(np.uint8), split=np.zeros(n, np.uint8),
                      attrs={"fx": FX, "fy": FY, "cx": CX, "cy": CY})


def blob_batch(u, v, rng):
    """Asymmetric Gaussian blobs: a main blob at (u, v) and a weaker one 8 px to its right."""
    rows, cols = np.mgrid[0:160, 0:160].astype(np.float64)
    img = np.exp(-((cols - u[:, None, None]) ** 2 + (rows - v[:, None, None]) ** 2) / (2 * 5.0 ** 2))
    side = 0.5 * np.exp(-((cols - u[:, None, None] - 8) ** 2 + (rows - v[:, None, None]) ** 2) / (2 * 1.5 ** 2))
    return torch.from_numpy(img).float().unsqueeze(1), torch.from_numpy(side).float().unsqueeze(1)


def centroid(img: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    w = img[:, 0].double().numpy()
    rows, cols = np.mgrid[0:160, 0:160]
    s = w.sum(axis=(1, 2))
    return (w * cols).sum(axis=(1, 2)) / s, (w * rows).sum(axis=(1, 2)) / s


def test_augmentation_moves_labels_with_the_image():
    rng = np.random.default_rng(0)
    n = 32
    u, v = rng.uniform(40, 120, n), rng.uniform(40, 120, n)
    main, side = blob_batch(u, v, rng)
    lab = {"u": u, "v": v, "d": np.full(n, 2.0), "yaw": np.full(n, 0.7), "led": np.zeros(n)}
    aug = Augment(flip=True, max_shift_px=8, max_scale=0.15)
    out_main, out = augment_batch(main, lab, np.random.default_rng(5), aug)
    out_side, _ = augment_batch(side, lab, np.random.default_rng(5), aug)  # same rng -> same transform
    cu, cv = centroid(out_main)
    assert np.max(np.abs(cu - out["u"])) < 0.05 and np.max(np.abs(cv - out["v"])) < 0.05
    flipped = centroid(out_side)[0] < cu  # the weak blob moved to the left of the main one
    assert 0 < flipped.sum() < n
    assert np.array_equal(out["yaw"], np.where(flipped, -0.7, 0.7))
    # apparent size: the blob's spread scales like 1/d, i.e. d' = d / scale
    spread = lambda img, c: np.sqrt((img[:, 0].double().numpy() * (np.arange(160)[None, None, :] - c[:, None, None]) ** 2).sum((1, 2)) / img[:, 0].double().numpy().sum((1, 2)))
    scale = spread(out_main, cu) / spread(main, u)
    assert np.max(np.abs(out["d"] - 2.0 / scale)) < 0.02


def test_flip_only_mirrors_u_exactly():
    rng = np.random.default_rng(1)
    img = torch.from_numpy(rng.integers(0, 256, (4, 1, 160, 160)).astype(np.float32))
    lab = {"u": np.array([0.0, 10, 79.5, 159]), "v": np.array([5.0, 6, 7, 8]), "d": np.ones(4),
           "yaw": np.ones(4), "led": np.zeros(4)}
    out_img, out = augment_batch(img, lab, np.random.default_rng(2), Augment(flip=True, max_shift_px=0))
    assert 0 < (out["yaw"] < 0).sum() < 4
    for i in range(4):
        if out["yaw"][i] < 0:
            assert out["u"][i] == 159 - lab["u"][i]
            assert torch.equal(out_img[i], img[i].flip(-1))
        else:
            assert out["u"][i] == lab["u"][i]
            assert torch.equal(out_img[i], img[i])
        assert out["v"][i] == lab["v"][i]


def test_integer_shift_is_an_exact_pixel_copy_with_replicated_border():
    img = torch.arange(160.0)[None, None, None, :].repeat(6, 1, 160, 1) + 1000 * torch.arange(160.0)[None, None, :, None]
    lab = {k: np.zeros(6) for k in ("u", "v", "d", "yaw", "led")}
    out_img, out = augment_batch(img, lab, np.random.default_rng(4), Augment(flip=False, max_shift_px=8))
    for i in range(6):
        tx, ty = int(out["u"][i]), int(out["v"][i])  # the labels at (0, 0) moved by the shift
        col = (np.arange(160) - tx).clip(0, 159)
        row = (np.arange(160) - ty).clip(0, 159)
        assert torch.equal(out_img[i, 0], torch.from_numpy(col[None, :] + 1000.0 * row[:, None]).float())


def test_frontnet_loss_closed_form():
    cam = {"fx": FX, "fy": FY, "cx": CX, "cy": CY}
    var = {"u": 4.0, "v": 4.0, "d": 0.25, "yaw": 1.0}
    # frame 0: (0, 0, 1) projects to (cx, cy) at 1 m, yaw right: error 0
    # frame 1: (0.1, 0, 0.5) projects to u = cx + 29, d = sqrt(0.26); labels off by 2 px, 1 px, 0, 0.5 rad
    pose = torch.tensor([[0.0, 0.0, 1.0, 0.3], [0.1, 0.0, 0.5, 0.0]])
    lab = {"u": np.array([CX, CX + FX * 0.2 - 2]), "v": np.array([CY, CY + 1]),
           "d": np.array([1.0, math.sqrt(0.26)]), "yaw": np.array([0.3, 0.5])}
    expected = (4 / 4 + 1 / 4 + 0 + 0.25 / 1) / 8
    assert abs(frontnet_loss(pose, lab, var, cam).item() - expected) < 1e-6
    # a depth at or behind the camera is projected at MIN_DEPTH, not divided by ~0
    behind = torch.tensor([[0.01, 0.0, -1.0, 0.0]])
    lab1 = {"u": np.array([CX + FX * 0.01 / MIN_DEPTH]), "v": np.array([CY]),
            "d": np.array([math.hypot(0.01, MIN_DEPTH)]), "yaw": np.array([0.0])}
    assert frontnet_loss(behind, lab1, var, cam).item() < 1e-9


def test_fcnn_loss_closed_form():
    logits = torch.zeros(2, 3, 4, 4)  # every sigmoid = 0.5, every BCE = ln 2 whatever the target
    maps = torch.zeros(2, 3, 4, 4)
    maps[0, 0, 1, 2] = 1.0
    maps[0, 1, 1, 2] = 2.0  # predicted 0.5 * 5 m = 2.5 m: squared error 0.25 m^2
    maps[0, 2, 1, 2] = 1.0
    maps[1, 0, 3, 0], maps[1, 0, 3, 1] = 0.25, 0.75  # second frame: weights 1/4, 3/4
    maps[1, 1, 3, 0], maps[1, 1, 3, 1] = 1.5, 3.5  # errors 1 m, 1 m
    terms = fcnn_loss_terms(logits, maps, d_max=5.0)
    assert abs(terms["position"].item() - 16 * math.log(2)) < 1e-5  # 16 cells per frame, mean over frames
    # weighted mean over target cells: (1 * 0.25 + 0.25 * 1 + 0.75 * 1) / (1 + 0.25 + 0.75)
    assert abs(terms["depth"].item() - 1.25 / 2) < 1e-6
    assert abs(terms["led"].item() - math.log(2)) < 1e-6
    # depth and LED off the target are ignored
    maps[0, 1, 0, 0] = 4.0
    maps[0, 2, 3, 3] = 1.0
    assert abs(fcnn_loss(logits, maps, d_max=5.0).item() - (17 * math.log(2) + 0.625)) < 1e-5


def fixed_loss(model, ds):
    from d2d_drone.data import gt_maps
    maps = gt_maps(ds.proj_u, ds.proj_v, ds.distance, ds.led_status)
    with torch.no_grad():
        return fcnn_loss(model.eval()(frames_to_input(ds.image)), torch.from_numpy(maps)).item()


@pytest.mark.slow  # 15-30 s of training: `make test` runs it, `make test-fast` not
def test_tiny_fcnn_training_lowers_the_loss_and_is_reproducible():
    ds = toy_dataset(64, seed=0)
    torch.manual_seed(0)
    model = build_model("fcnn")
    model.train()(frames_to_input(ds.image))  # BN running statistics of these frames, no weight update
    before = fixed_loss(model, ds)
    model, history = train_model("fcnn", ds, 4, model=model, batch=8, lr=3e-3, seed=0, progress=False)
    assert history[-1]["loss"] < history[0]["loss"]
    assert fixed_loss(model, ds) < before
    few = ds.subset(np.arange(32))
    a, ha = train_model("fcnn", few, 1, batch=16, seed=7, progress=False)
    b, hb = train_model("fcnn", few, 1, batch=16, seed=7, progress=False)
    assert ha[0]["loss"] == hb[0]["loss"]
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))


@pytest.mark.slow  # 15-30 s of training: `make test` runs it, `make test-fast` not
def test_tiny_frontnet_training_lowers_the_loss():
    ds = toy_dataset(64, seed=1)
    _, history = train_model("frontnet", ds, 4, batch=8, seed=0, progress=False)
    assert history[-1]["loss"] < history[0]["loss"]


def test_predict_decodes_a_frontnet_pose_with_the_camera():
    ds = toy_dataset(3, seed=2)
    model = build_model("frontnet")
    with torch.no_grad():  # a head that answers (x, y, z, yaw) = (0.1, -0.2, 1.0, 0) for every frame
        model.fc.weight.zero_()
        model.fc.bias.copy_(torch.tensor([0.1, -0.2, 1.0, 0.0]))
    pred = predict(model, ds)
    assert np.allclose(pred["u"], FX * 0.1 + CX) and np.allclose(pred["v"], -FY * 0.2 + CY)
    assert np.allclose(pred["d"], math.sqrt(0.01 + 0.04 + 1.0)) and pred["led"] is None


def test_split_train_val():
    ds = toy_dataset(20, seed=3)
    ds.split[:] = [0] * 14 + [1] * 4 + [2] * 2
    train, val = split_train_val(ds, val_frac=0.0)
    assert len(train) == 14 and len(val) == 4
    train, val = split_train_val(ds, val_frac=0.5, seed=1)
    assert len(train) == 7 and len(val) == 11
    assert set(train.proj_u.tolist()).isdisjoint(val.proj_u.tolist())


def test_train_cli_checkpoint_round_trip_and_evaluate(tmp_path, monkeypatch, capsys):
    data = tmp_path / "toy.h5"
    ds = toy_dataset(40, seed=4)
    ds.split[:32], ds.split[32:] = 0, 1
    save_dataset(ds, data)
    out = tmp_path / "m.pt"
    code, _, err = run_cli(monkeypatch, capsys, "train", "--arch", "fcnn", "--data", data, "--epochs", 1,
                           "--out", out, "--batch", 16, "--seed", 3)
    assert code == 0, err
    model = load_checkpoint(out)  # no training argument needed
    ckpt = torch.load(out, weights_only=False)
    assert ckpt["train"]["epochs"] == 1 and ckpt["train"]["n_train"] == 32 and ckpt["train"]["n_val"] == 8
    assert ckpt["train"]["history"][0]["val"]["n_frames"] == 8
    # the CLI trains exactly what the Python API trains with the same arguments
    ref, hist = train_model("fcnn", ds.subset(np.arange(32)), 1, batch=16, seed=3, progress=False)
    assert ckpt["train"]["final_loss"] == hist[-1]["loss"]
    assert all(torch.equal(x, y) for x, y in zip(model.state_dict().values(), ref.state_dict().values()))

    code, text, err = run_cli(monkeypatch, capsys, "evaluate", "--checkpoint", out, "--data", data,
                              "--json", tmp_path / "m.json", "--plots", tmp_path / "plots")
    assert code == 0, err
    report = json.loads((tmp_path / "m.json").read_text())
    in_view = int(((ds.proj_u >= -0.5) & (ds.proj_u < 159.5) & (ds.proj_v >= -0.5) & (ds.proj_v < 159.5)).sum())
    assert report["metrics"]["n_frames"] == 40 and report["metrics"]["n_in_view"] == in_view
    pred = predict(model, ds)
    err_px = np.hypot(pred["u"] - ds.proj_u, pred["v"] - ds.proj_v)
    assert abs(report["metrics"]["px_error"]["mean"] - err_px.mean()) < 1e-4
    assert "LED AUC" in text and "px" in text
    for name in ("scatter_uvd.png", "px_error_hist.png", "led_roc.png"):
        assert (tmp_path / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors_are_one_line_exit_2(tmp_path, monkeypatch, capsys):
    data = tmp_path / "toy.h5"
    save_dataset(toy_dataset(8, seed=5), data)
    frontnet_ckpt = tmp_path / "f.pt"
    save_checkpoint(build_model("frontnet"), frontnet_ckpt)
    out = tmp_path / "m.pt"
    cases = [
        (("train", "--arch", "fcnn", "--data", data, "--epochs", 1, "--out", out, "--init", frontnet_ckpt),
         "arch is 'frontnet', expected 'fcnn'"),
        (("train", "--arch", "fcnn", "--data", tmp_path / "missing.h5", "--epochs", 1, "--out", out),
         "missing.h5"),
        (("evaluate", "--checkpoint", tmp_path / "none.pt", "--data", data), "none.pt"),
        (("evaluate", "--checkpoint", frontnet_ckpt, "--data", data, "--split", 2), "no frames in split 2"),
    ]
    for args, culprit in cases:
        code, _, err = run_cli(monkeypatch, capsys, *args)
        assert code == 2, err
        assert err.startswith("error: ") and culprit in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists() and not list(tmp_path.glob(".m.pt*"))


def test_evaluate_cli_frontnet_has_no_led_output(tmp_path, monkeypatch, capsys):
    data = tmp_path / "toy.h5"
    save_dataset(toy_dataset(12, seed=6), data)
    ckpt = tmp_path / "f.pt"
    save_checkpoint(build_model("frontnet"), ckpt)
    code, text, err = run_cli(monkeypatch, capsys, "evaluate", "--checkpoint", ckpt, "--data", data,
                              "--json", tmp_path / "f.json", "--plots", tmp_path / "plots")
    assert code == 0, err
    report = json.loads((tmp_path / "f.json").read_text())
    assert report["arch"] == "frontnet" and report["metrics"]["led_auc"] is None
    assert "LED AUC: n/a" in text
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["px_error_hist.png", "scatter_uvd.png"]


def test_predict_projects_a_frontnet_depth_behind_the_camera_at_min_depth():
    ds = toy_dataset(2, seed=3)
    model = build_model("frontnet")
    with torch.no_grad():  # (x, y, z) = (0.02, 0.01, -0.5): no image point; projected at z = MIN_DEPTH
        model.fc.weight.zero_()
        model.fc.bias.copy_(torch.tensor([0.02, 0.01, -0.5, 0.0]))
    pred = predict(model, ds)
    assert MIN_DEPTH == 0.1  # the documented floor (README, models/frontnet.py)
    assert np.allclose(pred["u"], CX + FX * 0.2) and np.allclose(pred["v"], CY + FY * 0.1)
    assert np.allclose(pred["d"], math.sqrt(0.02 ** 2 + 0.01 ** 2 + 0.1 ** 2))
