"""Synthetic drone-to-drone frames: what the observer's 160x160 grayscale camera sees of a peer.

render_frames draws every frame's relative pose (drone.sample_poses) and LED state, then
renders chunks of CHUNK frames: a procedural room (background.py), occasional distractors
(dark blobs, X-shaped clutter, bright spots), the drone projected part by part with
analytic antialiasing inside a window around it (drone.py, raster.py; the window size
follows the distance so that far, small drones cost little), then the camera chain
(sensor.py). The LED blobs show only when the LED is on and the target is below the
observer (y > 0 in the y-down camera frame), whose camera then sees the drone's top side
where the LEDs sit; from below the LEDs are hidden by the body.
Deterministic for a seed: one numpy Generator drawn in a fixed order.
"""
from __future__ import annotations

import numpy as np

from d2d_drone.data import drone
from d2d_drone.data.background import render_backgrounds
from d2d_drone.data.blas_threads import single_thread_blas
from d2d_drone.data.camera import Camera
from d2d_drone.data.raster import (WindowCanvas, capsule_coverage, conic_coverage, ellipse_conic, gaussian_blob,
                                    union)
from d2d_drone.data.schema import D2DDataset
from d2d_drone.data.sensor import apply_camera
from d2d_deploy.progress import progress_bar

GENERATOR = "d2d_deploy.synth"
GENERATOR_VERSION = "1.2"
CHUNK = 64  # frames rendered together (the output depends on it; part of GENERATOR_VERSION)
HALF_SIZES = np.array([8, 12, 16, 24, 32, 40, 56])  # px, drone window half-sizes (2 x 56 < 160)
DISTRACTOR_HALF = 24  # px
CLEAN_BACKGROUND = 0.6  # radiance of the plain background of clean frames
# body and rotor tones are ratios to the mean radiance around the drone (it is lit like the room);
# in clean frames: body 0.2 * 0.6 = 0.12, rotors 0.35 of radiance
CLEAN_LOOK = {"body": 0.2, "rotor_tone": 0.35 / 0.6, "rotor_opacity": 0.35, "rotor_softness": 1.5, "led_gain": 1.0}


def _drone_look(rng: np.random.Generator, n: int, clean: bool) -> dict[str, np.ndarray]:
    if clean:
        return {k: np.full(n, v, dtype=np.float32) for k, v in CLEAN_LOOK.items()}
    lighter = rng.random(n) < 0.05  # over a dark floor or shadow the drone is the brighter one
    return {"body": np.where(lighter, rng.uniform(1.6, 2.4, n), rng.uniform(0.06, 0.35, n)),
            "rotor_tone": rng.uniform(0.3, 0.9, n), "rotor_opacity": rng.uniform(0.15, 0.5, n),
            "rotor_softness": rng.uniform(1.2, 3.0, n), "led_gain": rng.uniform(0.6, 1.5, n)}


def _paint_drones(canvas: WindowCanvas, pose, look, led_visible, camera: Camera) -> None:
    """Composite every frame's drone into the canvas, one group of equal window size at a time."""
    u, v = camera.project(pose[:, :3])
    need = drone.window_half_size(pose[:, 2], camera)
    bins = np.minimum(np.searchsorted(HALF_SIZES, need), len(HALF_SIZES) - 1)
    for b in np.unique(bins):
        sel = np.flatnonzero(bins == b)
        half = int(HALF_SIZES[b])
        size = 2 * half
        u0, v0 = canvas.clamp_corner(np.round(u[sel]) - half, np.round(v[sel]) - half, size)
        prims = drone.drone_primitives(pose[sel], camera, u0.astype(np.float64), v0.astype(np.float64))
        grid = np.arange(size, dtype=np.float32)
        body = union([conic_coverage(prims["body"][:, p], grid, grid) for p in range(prims["body"].shape[1])]
                     + [capsule_coverage(prims["arms"][:, a], prims["arm_half_width"][:, a], grid, grid)
                        for a in range(2)])
        soft = look["rotor_softness"][sel, None, None]
        opacity = look["rotor_opacity"][sel, None, None]
        rotor = union([opacity * conic_coverage(prims["rotors"][:, p], grid, grid, soft)
                       for p in range(prims["rotors"].shape[1])])
        patch = canvas.window(sel, u0, v0, size)
        local = patch.mean(axis=(1, 2), keepdims=True)
        body_tone, rotor_tone = look["body"][sel, None, None] * local, look["rotor_tone"][sel, None, None] * local
        behind = patch * (1 - body) * (1 - rotor)
        # seen from below (y < 0) the body hides the rotors above it; from above the rotors are in front
        from_below = (pose[sel, 1] < 0)[:, None, None]
        patch = behind + np.where(from_below, rotor_tone * rotor * (1 - body) + body_tone * body,
                                  body_tone * body * (1 - rotor) + rotor_tone * rotor)
        lit = np.flatnonzero(led_visible[sel])
        if lit.size:
            sigma = np.maximum(prims["led_radius"][lit], 0.6)
            light = sum(gaussian_blob(prims["leds"][lit, i], sigma[:, i], grid, grid) for i in range(2))
            patch[lit] += look["led_gain"][sel[lit], None, None] * light
        canvas.put(sel, u0, v0, size, patch.astype(np.float32))


def _paint_distractors(rng: np.random.Generator, canvas: WindowCanvas, camera: Camera) -> None:
    """Occasional clutter: 10% dark blobs, 10% X-shaped dark clutter, 10% bright spots."""
    n = canvas.data.shape[0]
    kind = rng.choice(4, n, p=[0.7, 0.1, 0.1, 0.1])  # 0 none, 1 blob, 2 X, 3 bright spot
    size = 2 * DISTRACTOR_HALF
    centre_u = rng.uniform(0, camera.width, n)
    centre_v = rng.uniform(0, camera.height, n)
    tone = rng.uniform(0.1, 0.7, n).astype(np.float32)  # ratio to the local mean radiance, like the drone
    axes = rng.uniform(2.0, 14.0, (n, 2))
    angle = rng.uniform(0, np.pi, n)
    cross = angle + rng.uniform(np.pi / 3, 2 * np.pi / 3, n)  # the X's second arm
    arm = rng.uniform(3.0, 20.0, n)
    half_width = rng.uniform(0.4, 2.0, n)
    softness = rng.uniform(1.0, 4.0, n).astype(np.float32)
    spot_sigma, spot_gain = rng.uniform(0.6, 2.5, n), rng.uniform(0.3, 1.2, n).astype(np.float32)
    grid = np.arange(size, dtype=np.float32)
    for k in (1, 2, 3):
        sel = np.flatnonzero(kind == k)
        if not sel.size:
            continue
        u0, v0 = canvas.clamp_corner(np.round(centre_u[sel]) - DISTRACTOR_HALF,
                                     np.round(centre_v[sel]) - DISTRACTOR_HALF, size)
        mid = np.stack([centre_u[sel] - u0, centre_v[sel] - v0], axis=1)  # the centre in window coordinates
        patch = canvas.window(sel, u0, v0, size)
        if k == 3:
            patch += spot_gain[sel, None, None] * gaussian_blob(mid, spot_sigma[sel], grid, grid)
        else:
            if k == 1:
                cover = conic_coverage(ellipse_conic(mid, axes[sel], angle[sel]), grid, grid,
                                       softness[sel, None, None])
            else:
                arms = []
                for a in (angle[sel], cross[sel]):
                    d = arm[sel, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
                    ends = np.stack([mid - d, mid + d], axis=1)
                    arms.append(capsule_coverage(ends, half_width[sel], grid, grid))
                cover = union(arms)
            patch += cover * (tone[sel, None, None] * patch.mean(axis=(1, 2), keepdims=True) - patch)
        canvas.put(sel, u0, v0, size, patch)


def _render_chunk(rng, images, poses, leds, camera: Camera, clean: bool) -> None:
    """Render the frames of one chunk into `images` (uint8 [m, H, W])."""
    m = images.shape[0]
    if clean:
        scene = np.full((m, camera.height, camera.width), CLEAN_BACKGROUND, dtype=np.float32)
    else:
        scene = render_backgrounds(rng, m, camera.height, camera.width)
    canvas = WindowCanvas(scene)
    if not clean:
        _paint_distractors(rng, canvas, camera)
    look = {k: np.asarray(v, dtype=np.float32) for k, v in _drone_look(rng, m, clean).items()}
    visible = ((leds == 1) & drone.led_side_in_view(poses[:, 1])).astype(np.float32)
    _paint_drones(canvas, poses, look, visible, camera)
    if clean:
        images[:] = np.round(np.clip(scene, 0, 1) * 255).astype(np.uint8)
    else:
        images[:] = apply_camera(rng, scene)


def render_frames(n: int, seed: int, camera: Camera | None = None, *, clean: bool = False,
                  pose: np.ndarray | None = None, led_status: np.ndarray | None = None,
                  progress: bool = True) -> D2DDataset:
    """Render n frames (split all 0 = train).

    clean=True: plain background (radiance CLEAN_BACKGROUND), no distractors, fixed drone
    look, no blur/noise/vignetting, linear 8-bit output (for tests). `pose` [n, 6] (x, y, z m,
    yaw, pitch, roll rad) and `led_status` [n] override the random draws.
    """
    if n < 0:
        raise ValueError(f"n = {n} frames: must be >= 0")
    camera = camera or Camera()
    rng = np.random.default_rng(seed)
    poses = drone.sample_poses(rng, n, camera)
    leds = rng.integers(0, 2, n).astype(np.uint8)
    if pose is not None:
        poses = np.asarray(pose, dtype=np.float64).reshape(n, 6)
    if led_status is not None:
        leds = np.asarray(led_status, dtype=np.uint8).reshape(n)
    images = np.empty((n, camera.height, camera.width), dtype=np.uint8)
    with single_thread_blas():
        for start in progress_bar(range(0, n, CHUNK), desc="synth", unit="chunk", enabled=progress, leave=False):
            _render_chunk(rng, images[start:start + CHUNK], poses[start:start + CHUNK], leds[start:start + CHUNK],
                          camera, clean)
    u, v = camera.project(poses[:, :3])
    attrs = {**camera.intrinsics(), "generator": GENERATOR, "generator_version": GENERATOR_VERSION,
             "seed": int(seed), "clean": bool(clean), "depth_sampling": "z log-uniform in 0.3-2.5 m",
             "led_visible_rule": "blob drawn iff led_status == 1 and y > 0 (target below the observer: its top is seen)"}
    return D2DDataset(image=images, proj_u=u.astype(np.float32), proj_v=v.astype(np.float32),
                      distance=np.linalg.norm(poses[:, :3], axis=1).astype(np.float32),
                      pose_rel=poses[:, :4].astype(np.float32), led_status=leds,
                      split=np.zeros(n, dtype=np.uint8), attrs=attrs)
