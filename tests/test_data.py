"""Tests of d2d_drone.data: camera, ground-truth maps, HDF5 schema/loader, renderer, `synth` CLI.

Expected values are derived independently: closed-form disc areas, a supersampled disc
rasterized here, the dark-pixel centroid of clean renders, hand-built HDF5 files.
"""
from __future__ import annotations

import json
import math
import sys

import h5py
import numpy as np
import pytest

from d2d_drone.data import (SCHEMA, Camera, D2DDataset, assign_split, gt_maps, load_dataset, render_frames,
                             save_dataset)
from d2d_drone.data.drone import sample_poses
from d2d_deploy.errors import DataError

DISC_CELL = math.pi * 16 / 64  # a whole radius-4 disc inside one 8x8 cell


# ---------------------------------------------------------------- camera

def test_camera_project_closed_form():
    cam = Camera()
    u, v = cam.project(np.array([[0.0, 0.0, 1.0], [1.0, -0.5, 2.0], [0.1, 0.2, -1.0]]))
    assert u[0] == 80.0 and v[0] == 80.0
    assert u[1] == pytest.approx(80 + 145 * 0.5) and v[1] == pytest.approx(80 - 145 * 0.25)
    assert np.isnan(u[2]) and np.isnan(v[2])  # behind the camera
    cam2 = Camera(fx=100.0, fy=120.0, cx=70.0, cy=60.0)
    u, v = cam2.project(np.array([[0.3, 0.6, 1.5]]))
    assert u[0] == pytest.approx(70 + 100 * 0.2) and v[0] == pytest.approx(60 + 120 * 0.4)


# ---------------------------------------------------------------- ground-truth maps

def supersampled_position_map(u, v, radius=4.0, sub=16):
    """Independent reference: point-sample the disc at sub x sub points per pixel (centres at integers), pool 8x8."""
    offsets = (np.arange(sub) + 0.5) / sub - 0.5
    xs = (np.arange(160)[:, None] + offsets[None, :]).reshape(-1)  # every sample's coordinate
    inside = ((xs[None, :] - u) ** 2 + (xs[:, None] - v) ** 2) < radius ** 2
    per_pixel = inside.reshape(160, sub, 160, sub).mean(axis=(1, 3))
    return per_pixel.reshape(20, 8, 20, 8).mean(axis=(1, 3))


def test_gt_disc_inside_one_cell_closed_form():
    # cell (row 5, col 10) covers u in [79.5, 87.5), v in [39.5, 47.5); its centre (83.5, 43.5)
    maps = gt_maps([83.5], [43.5], [1.7], [1])
    expected = np.zeros((20, 20))
    expected[5, 10] = DISC_CELL
    np.testing.assert_allclose(maps[0, 0], expected, atol=1e-6)
    assert maps.shape == (1, 3, 20, 20) and maps.dtype == np.float32


def test_gt_cell_boundary_and_corner_split_the_disc_exactly():
    edge = gt_maps([79.5], [43.5], [1.0], [0])[0, 0]  # on the boundary between columns 9 and 10
    assert edge[5, 9] == pytest.approx(DISC_CELL / 2, abs=1e-6)
    assert edge[5, 10] == pytest.approx(DISC_CELL / 2, abs=1e-6)
    assert np.count_nonzero(edge) == 2
    corner = gt_maps([79.5], [39.5], [1.0], [0])[0, 0]  # the corner of four cells
    np.testing.assert_allclose(corner[4:6, 9:11], np.full((2, 2), DISC_CELL / 4), atol=1e-6)
    assert np.count_nonzero(corner) == 4


@pytest.mark.parametrize("u,v", [(37.21, 101.9), (80.0, 80.0), (3.3, 150.7), (158.9, 0.2), (121.45, 64.05)])
def test_gt_position_map_matches_supersampled_disc(u, v):
    maps = gt_maps([u], [v], [2.0], [1])[0, 0]
    np.testing.assert_allclose(maps, supersampled_position_map(u, v), atol=4e-3)


def test_gt_image_edge_and_out_of_frame():
    half = gt_maps([-0.5], [83.5], [1.0], [1])[0, 0]  # centre on the left edge: half the disc is on the image
    assert half.sum() == pytest.approx(DISC_CELL / 2, abs=1e-6)
    out = gt_maps([-0.51, 159.5, 80.0, np.nan, 80.0], [80.0, 80.0, 160.2, 80.0, -3.0], [1.0] * 5, [1] * 5)
    assert not out.any()  # all-zero maps (all channels) when the centre is off the image


def test_gt_depth_and_led_channels_follow_the_position_support():
    maps = gt_maps([37.21, 83.5], [101.9, 43.5], [2.25, 0.8], [1, 0])
    for k, (dist, led) in enumerate([(2.25, 1), (0.8, 0)]):
        support = maps[k, 0] > 0
        assert support.any()
        np.testing.assert_array_equal(maps[k, 1], np.where(support, np.float32(dist), 0))
        np.testing.assert_array_equal(maps[k, 2], np.where(support, led, 0))


# ---------------------------------------------------------------- HDF5 schema and loader

def small_dataset(n=6, seed=0) -> D2DDataset:
    rng = np.random.default_rng(seed)
    return D2DDataset(image=rng.integers(0, 256, (n, 160, 160), dtype=np.uint8),
                      proj_u=rng.uniform(0, 160, n).astype(np.float32), proj_v=rng.uniform(0, 160, n).astype(np.float32),
                      distance=rng.uniform(0.3, 3, n).astype(np.float32),
                      pose_rel=rng.normal(size=(n, 4)).astype(np.float32),
                      led_status=rng.integers(0, 2, n).astype(np.uint8),
                      split=np.array([0, 1, 2, 0, 1, 0][:n], dtype=np.uint8), attrs={"seed": 7, "generator": "test"})


def test_hdf5_round_trip_is_exact(tmp_path):
    ds = small_dataset()
    path = tmp_path / "d.h5"
    save_dataset(ds, path)
    back = load_dataset(path)
    for name, (dtype, suffix) in SCHEMA.items():
        got, want = getattr(back, name), getattr(ds, name)
        assert got.dtype == dtype and got.shape == (6,) + suffix
        np.testing.assert_array_equal(got, want)
    assert back.attrs["seed"] == 7 and back.attrs["generator"] == "test"
    assert back.attrs["fx"] == 145.0 and back.attrs["cy"] == 80.0  # intrinsics default when absent
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind
    val = load_dataset(path, split=1)
    np.testing.assert_array_equal(val.image, ds.image[[1, 4]])
    first_train = load_dataset(path, split=0, max_frames=2)
    np.testing.assert_array_equal(first_train.distance, ds.distance[[0, 3]])
    assert len(ds.subset(np.array([True, False, True, False, False, False]))) == 2


def write_fields(path, ds, drop=(), replace=None, extra=None):
    with h5py.File(path, "w") as f:
        for name in SCHEMA:
            if name in drop:
                continue
            f.create_dataset(name, data=(replace or {}).get(name, getattr(ds, name)))
        for name, data in (extra or {}).items():
            f.create_dataset(name, data=data)
        f.attrs["fx"] = 150.5


def test_loader_reads_a_foreign_file_with_extra_fields(tmp_path):
    ds = small_dataset()
    path = tmp_path / "real.h5"
    write_fields(path, ds, replace={"proj_u": ds.proj_u.astype(np.float64), "split": ds.split.astype(np.int64)},
                 extra={"imu": np.zeros((6, 9))})
    back = load_dataset(path)
    assert back.proj_u.dtype == np.float32 and back.split.dtype == np.uint8
    np.testing.assert_array_equal(back.proj_u, ds.proj_u)
    assert back.attrs["fx"] == 150.5 and back.attrs["fy"] == 145.0


@pytest.mark.parametrize("case,needle", [
    ("missing", "distance"), ("dtype", "proj_u"), ("length", "led_status"), ("shape", "pose_rel"),
    ("range", "led_status")])
def test_loader_errors_name_the_field(tmp_path, case, needle):
    ds = small_dataset()
    path = tmp_path / f"{case}.h5"
    if case == "missing":
        write_fields(path, ds, drop=("distance",))
    elif case == "dtype":
        write_fields(path, ds, replace={"proj_u": np.arange(6, dtype=np.int32)})
    elif case == "length":
        write_fields(path, ds, replace={"led_status": ds.led_status[:5]})
    elif case == "shape":
        write_fields(path, ds, replace={"pose_rel": ds.pose_rel[:, :3]})
    else:
        write_fields(path, ds, replace={"led_status": np.full(6, 3, dtype=np.uint8)})
    with pytest.raises(DataError) as err:
        load_dataset(path)
    message = str(err.value)
    assert f"'{needle}'" in message and str(path) in message and "\n" not in message


def test_loader_errors_missing_and_not_hdf5(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_dataset(tmp_path / "nope.h5")
    bogus = tmp_path / "bogus.h5"
    bogus.write_text("not an hdf5 file\n")
    with pytest.raises(DataError, match="not an HDF5 file"):
        load_dataset(bogus)


def test_assign_split_counts_and_determinism():
    split = assign_split(1000, 3, 0.1, 0.25)
    assert np.bincount(split, minlength=3).tolist() == [650, 100, 250]
    np.testing.assert_array_equal(split, assign_split(1000, 3, 0.1, 0.25))
    assert not np.array_equal(split, assign_split(1000, 4, 0.1, 0.25))
    assert not assign_split(50, 0).any()


# ---------------------------------------------------------------- renderer

def poses_at(u, v, z, rng):
    n = len(u)
    return np.stack([(u - 80) * z / 145, (v - 80) * z / 145, z, rng.uniform(-np.pi, np.pi, n),
                     rng.uniform(-0.17, 0.17, n), rng.uniform(-0.17, 0.17, n)], axis=1)


def test_rendered_body_centre_lands_on_the_projection():
    rng = np.random.default_rng(11)
    n = 40
    u, v, z = rng.uniform(30, 130, n), rng.uniform(30, 130, n), rng.uniform(0.4, 2.0, n)
    ds = render_frames(n, 0, clean=True, pose=poses_at(u, v, z, rng), led_status=np.zeros(n), progress=False)
    np.testing.assert_allclose(ds.proj_u, u, atol=1e-4)
    np.testing.assert_allclose(ds.proj_v, v, atol=1e-4)
    # darkness below the midpoint of background (0.6 * 255) and body (0.12 * 255): the body, not the rotors
    weight = np.clip((153 + 31) / 2 - ds.image.astype(np.float64), 0, None)
    rows, cols = np.mgrid[0:160, 0:160]  # pixel centres at integer coordinates
    cu = (weight * cols).sum(axis=(1, 2)) / weight.sum(axis=(1, 2))
    cv = (weight * rows).sum(axis=(1, 2)) / weight.sum(axis=(1, 2))
    err = np.hypot(cu - u, cv - v)
    assert err.max() < 1.5 and err.mean() < 0.4, err


def test_projected_ellipsoid_outline_touches_the_projected_surface():
    """The dual-conic outline of each body part vs its 3D surface points projected one by one."""
    from d2d_drone.data import drone
    pose = np.array([[0.12, -0.08, 0.45, 0.7, 0.15, -0.1]])
    cam = Camera()
    prims = drone.drone_primitives(pose, cam, np.zeros(1), np.zeros(1))
    rot = drone.attitude(pose[:, 3], pose[:, 4], pose[:, 5])[0]
    theta, phi = np.meshgrid(np.linspace(0, np.pi, 181), np.linspace(0, 2 * np.pi, 361))
    sphere = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], -1).reshape(-1, 3)
    for (centre, axes), coef in zip(drone.BODY_ELLIPSOIDS + drone.ROTOR_ELLIPSOIDS,
                                    np.concatenate([prims["body"][0], prims["rotors"][0]])):
        u, v = cam.project(pose[0, :3] + (sphere * axes + centre) @ rot.T)
        a, b, c, d, e, f = coef[:6]
        value = a * u * u + 2 * b * u * v + c * v * v + 2 * d * u + 2 * e * v + f
        dist = value / (2 * np.hypot(a * u + b * v + d, b * u + c * v + e))
        assert dist.max() == pytest.approx(0.0, abs=0.02)  # the outermost points lie on the outline (px)
        assert dist.min() < -0.1 or coef[6] < 0.2  # and the others inside it


def test_led_blob_only_when_on_and_target_below():
    rng = np.random.default_rng(2)
    pose = poses_at(np.full(3, 80.0), np.array([100.0, 60.0, 100.0]), np.full(3, 0.8), rng)  # below, above, below
    ds = render_frames(3, 0, clean=True, pose=pose, led_status=np.array([1, 1, 0]), progress=False)
    background = round(0.6 * 255)
    assert ds.image[0].max() > background + 60  # LED on, target below (y > 0): its top is seen, bright blob
    assert ds.image[1].max() <= background  # LED on but target above (y < 0): LEDs hidden, no blob
    assert ds.image[2].max() <= background  # LED off


def test_render_is_deterministic_and_well_formed():
    a = render_frames(70, 5, progress=False)
    b = render_frames(70, 5, progress=False)
    c = render_frames(70, 6, progress=False)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)
    assert a.image.dtype == np.uint8 and a.image.shape == (70, 160, 160) and not a.split.any()
    np.testing.assert_allclose(a.distance, np.linalg.norm(a.pose_rel[:, :3], axis=1), rtol=1e-6)
    assert a.attrs["generator"] == "d2d_deploy.synth" and a.attrs["seed"] == 5
    assert 20 < a.image.mean() < 235 and a.image.std() > 10


def test_pose_distribution():
    cam = Camera()
    pose = sample_poses(np.random.default_rng(0), 20000, cam)
    assert pose[:, 2].min() >= 0.3 and pose[:, 2].max() <= 2.5
    u, v = cam.project(pose[:, :3])
    out = 1 - cam.in_frame(u, v).mean()
    assert 0.02 < out < 0.08  # a few percent of centres off the image
    assert np.abs(pose[:, 4:]).max() <= np.radians(10) + 1e-12
    assert 0.45 < (pose[:, 1] < 0).mean() < 0.55


# ---------------------------------------------------------------- CLI

def run_cli(monkeypatch, *args) -> int:
    from d2d_deploy.cli import main
    monkeypatch.setattr(sys, "argv", ["d2d-deploy", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
        raise SystemExit(0)
    return exit_info.value.code


def test_synth_cli_writes_a_dataset(tmp_path, monkeypatch, capsys):
    out = tmp_path / "s.h5"
    assert run_cli(monkeypatch, "synth", "--n", "20", "--seed", "4", "--out", str(out), "--val-frac", "0.25") == 0
    ds = load_dataset(out)
    assert len(ds) == 20 and int((ds.split == 1).sum()) == 5 and ds.attrs["seed"] == 4
    assert "20 frames" in capsys.readouterr().out


def test_synth_cli_json_summary_counts_lit_leds_on_the_seen_side(tmp_path, monkeypatch, capsys):
    out = tmp_path / "j.h5"
    assert run_cli(monkeypatch, "synth", "--n", "64", "--seed", "5", "--out", str(out), "--json") == 0
    summary = json.loads(capsys.readouterr().out)
    ds = load_dataset(out)
    lit_and_seen = sum(1 for led, y in zip(ds.led_status, ds.pose_rel[:, 1]) if led == 1 and y > 0)
    assert 0 < lit_and_seen < 64
    assert summary["led_visible_frac"] == round(lit_and_seen / 64, 4)
    assert summary["led_on_frac"] == round(float(ds.led_status.sum()) / 64, 4)


def test_synth_cli_bad_n_exits_2(tmp_path, monkeypatch):
    out = tmp_path / "bad.h5"
    assert run_cli(monkeypatch, "synth", "--n", "0", "--out", str(out)) == 2
    assert run_cli(monkeypatch, "synth", "--n", "5", "--out", str(out), "--val-frac", "0.7", "--test-frac", "0.5") == 2
    assert not out.exists()
