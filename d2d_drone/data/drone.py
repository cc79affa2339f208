"""The target: a Crazyflie-like nano-drone, its random relative pose, and its image primitives.

Body frame: x forward, y left, z up (metres), origin at the centre of the dark body mass
(the PCB/battery/deck stack and the arms are symmetric about it), so the body's image
centre lands on the projection (proj_u, proj_v) of the origin. With zero attitude the body
axes map to the camera's (OpenCV) z, -x, -y: the target faces away from the observer.
Yaw turns about the body's up axis (positive counter-clockwise seen from above), then
pitch, then roll (intrinsic Z-Y-X).

Parts: a flat ellipsoidal body stack, two crossed arms (capsules, 92 mm motor-to-motor
diagonal), four motor pods (ellipsoids) at the arm tips, four rotor discs above them
(47 mm propellers, drawn as thin ellipsoids so that edge-on discs stay well conditioned)
and two status LEDs on the top side. An ellipsoid with centre c and axes R diag(s) in the
camera frame projects exactly to the conic whose dual is K (R diag(s^2) R^T - c c^T) K^T.
"""
from __future__ import annotations

import numpy as np

from d2d_drone.data.camera import Camera

ARM_TIP = 0.046 / np.sqrt(2)  # m: motor axes at (+-a, +-a, 0), 92 mm apart on the diagonal
ARM_WIDTH = 0.005  # m
ROTOR_RADIUS = 0.0235  # m
ROTOR_HEIGHT = 0.012  # m above the arm plane
ROTOR_THICKNESS = 0.0012  # m, semi-axis along the rotor axis
LED_POSITIONS = np.array([[-0.015, 0.010, 0.0115], [-0.015, -0.010, 0.0115]])  # rear, top side
LED_RADIUS = 0.0025  # m, apparent radius of the glow
BOUNDING_RADIUS = 0.072  # m, a sphere around the body that contains every part

_TIPS = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]], dtype=np.float64) * [ARM_TIP, ARM_TIP, 0]
# (centre, semi-axes) in the body frame, axis-aligned with it
# body: PCB, battery and deck stack, 34 x 30 x 22 mm; motor pods 7 x 16 mm
BODY_ELLIPSOIDS = [(np.zeros(3), np.array([0.017, 0.015, 0.011]))] + [
    (tip, np.array([0.0035, 0.0035, 0.008])) for tip in _TIPS]
ROTOR_ELLIPSOIDS = [(tip + [0, 0, ROTOR_HEIGHT], np.array([ROTOR_RADIUS, ROTOR_RADIUS, ROTOR_THICKNESS]))
                    for tip in _TIPS]
ARMS = [(_TIPS[0], _TIPS[2]), (_TIPS[1], _TIPS[3])]  # segment endpoints in the body frame
_BODY_TO_CAMERA = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def led_side_in_view(y: np.ndarray) -> np.ndarray:
    """True where the observer sees the target's top, where the LEDs sit: the target is below
    the observer, y > 0 in the y-down camera frame (m). From below, the body hides them."""
    return np.asarray(y) > 0


def attitude(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """[n, 3, 3] rotation taking body-frame vectors to the camera frame."""
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    r = np.empty(yaw.shape + (3, 3))
    r[..., 0, 0], r[..., 0, 1], r[..., 0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    r[..., 1, 0], r[..., 1, 1], r[..., 1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    r[..., 2, 0], r[..., 2, 1], r[..., 2, 2] = -sp, cp * sr, cp * cr
    return _BODY_TO_CAMERA @ r


def sample_poses(rng: np.random.Generator, n: int, camera: Camera, border_frac: float = 0.08) -> np.ndarray:
    """[n, 6] x, y, z (m, camera frame), yaw, pitch, roll (rad).

    Depth z is log-uniform in 0.3-2.5 m: half of the frames nearer than 0.87 m, a quarter
    beyond 1.5 m (where the drone is 6-10 px wide).
    The centre's image point is uniform over the image inset by 6 px, except for a
    `border_frac` share of frames whose centre lies within 16 px of an edge on either side
    of it (about half of those are out of frame). Yaw is uniform in [-pi, pi], pitch and
    roll uniform in +-10 deg.
    """
    z = np.exp(rng.uniform(np.log(0.3), np.log(2.5), n))
    u = rng.uniform(6.0, camera.width - 7.0, n)
    v = rng.uniform(6.0, camera.height - 7.0, n)
    border = rng.random(n) < border_frac
    edge = rng.integers(0, 4, n)  # 0 left, 1 right, 2 top, 3 bottom
    offset = rng.uniform(-16.0, 16.0, n)
    u = np.where(border & (edge == 0), -0.5 + offset, np.where(border & (edge == 1), camera.width - 0.5 + offset, u))
    v = np.where(border & (edge == 2), -0.5 + offset, np.where(border & (edge == 3), camera.height - 0.5 + offset, v))
    x = (u - camera.cx) * z / camera.fx
    y = (v - camera.cy) * z / camera.fy
    yaw = rng.uniform(-np.pi, np.pi, n)
    pitch, roll = rng.uniform(-np.radians(10), np.radians(10), (2, n))
    return np.stack([x, y, z, yaw, pitch, roll], axis=1)


def window_half_size(z: np.ndarray, camera: Camera, margin_px: float = 4.0) -> np.ndarray:
    """Half-size (px) of a square window that contains the whole projected drone at depth z."""
    reach = max(camera.fx, camera.fy) * BOUNDING_RADIUS / np.maximum(z - BOUNDING_RADIUS, 1e-3)
    return np.ceil(reach + margin_px)


def _intrinsics(camera: Camera, u0: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """[n, 3, 3] camera matrices whose image origin is moved to (u0, v0), a window's corner pixel."""
    k = np.zeros(u0.shape + (3, 3))
    k[..., 0, 0], k[..., 1, 1], k[..., 2, 2] = camera.fx, camera.fy, 1.0
    k[..., 0, 2], k[..., 1, 2] = camera.cx - u0, camera.cy - v0
    return k


def _conics(rot, t, k, parts) -> np.ndarray:
    """[n, P, 7]: conic coefficients (a, b, c, d, e, f) of a u^2 + 2b uv + c v^2 + 2d u + 2e v + f,
    negative inside the projected ellipsoid and scaled so that the quadratic part has unit
    size, then the ellipse's minor semi-axis in px."""
    out = []
    for centre_b, axes_b in parts:
        c = t + rot @ centre_b  # [n, 3]
        shape = (rot * axes_b[None, None, :] ** 2) @ np.swapaxes(rot, 1, 2)
        dual = k @ (shape - c[:, :, None] * c[:, None, :]) @ np.swapaxes(k, 1, 2)
        conic = np.linalg.inv(dual)
        centre_img = k @ c[:, :, None]
        inside = (np.swapaxes(centre_img, 1, 2) @ conic @ centre_img)[:, 0, 0]
        scale = -np.sign(inside) / np.abs(conic[:, :2, :2]).max(axis=(1, 2))
        conic = conic * scale[:, None, None]
        # f = (p - m)^T Q (p - m) + f(m): along an eigenvector of Q the semi-axis^2 is
        # -f(m) / eigenvalue, so the largest eigenvalue gives the minor semi-axis
        quad = conic[:, :2, :2]
        centre = -np.linalg.solve(quad, conic[:, :2, 2:3])
        f_centre = (conic[:, :2, 2:3] * centre).sum(axis=(1, 2)) + conic[:, 2, 2]
        minor = np.sqrt(np.maximum(-f_centre, 0.0) / np.linalg.eigvalsh(quad)[:, 1])
        out.append(np.stack([conic[:, 0, 0], conic[:, 0, 1], conic[:, 1, 1],
                             conic[:, 0, 2], conic[:, 1, 2], conic[:, 2, 2], minor], axis=1))
    return np.stack(out, axis=1)


def _project(points_cam: np.ndarray, k: np.ndarray) -> np.ndarray:
    """[n, M, 3] camera-frame points -> [n, M, 2] window pixel coordinates."""
    h = points_cam @ np.swapaxes(k, 1, 2)
    return h[..., :2] / h[..., 2:3]


def drone_primitives(pose: np.ndarray, camera: Camera, u0: np.ndarray, v0: np.ndarray) -> dict:
    """Image-space primitives of the drone in window coordinates (window corner pixel at (u0, v0)).

    Returns body/rotor conics [n, P, 7], arm segments [n, 2, 2, 2] (arm, end, uv) with
    half-widths [n, 2] (px), LED centres [n, 2, 2] (px) and glow radii [n, 2] (px).
    """
    rot = attitude(pose[:, 3], pose[:, 4], pose[:, 5])
    t = pose[:, :3]
    k = _intrinsics(camera, u0, v0)
    ends_b = np.array([[a, b] for a, b in ARMS])  # [2, 2, 3]
    ends_c = t[:, None, None, :] + np.einsum("nij,abj->nabi", rot, ends_b)
    arms = _project(ends_c.reshape(len(t), 4, 3), k).reshape(len(t), 2, 2, 2)
    arm_depth = ends_c[..., 2].mean(axis=2)
    leds_c = t[:, None, :] + np.einsum("nij,aj->nai", rot, LED_POSITIONS)
    return {
        "body": _conics(rot, t, k, BODY_ELLIPSOIDS),
        "rotors": _conics(rot, t, k, ROTOR_ELLIPSOIDS),
        "arms": arms,
        "arm_half_width": 0.5 * ARM_WIDTH * camera.fx / arm_depth,
        "leds": _project(leds_c, k),
        "led_radius": LED_RADIUS * camera.fx / leds_c[..., 2],
    }
