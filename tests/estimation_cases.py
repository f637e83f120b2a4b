"""Hand-built flights for the estimator's tests: a drone on a known path, its IMU and the
pixels of a ring of gates, all analytic (no simulator)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from icarus.camera import CameraConfig, project
from icarus.estimation import EstimatorConfig, GateCornerESKF
from icarus.estimation.eskf import CameraModel, inject
from icarus.estimation.filter import initial_covariance
from icarus.estimation.gate_map import gate_corners
from icarus.state import GRAVITY, euler_to_quat, quat_to_rotmat

DT = 0.02  # s, the 50 Hz control clock


def ring_track(num: int, env: int, radius: float = 6.0, height: float = 2.0):
    """A TrackBatch-like ring of ``num`` gates on a circle, each facing along it."""
    theta = np.arange(num) * 2 * np.pi / num
    tangent = np.stack([-np.sin(theta), np.cos(theta), 0 * theta], 1)
    lateral = np.stack([-np.cos(theta), -np.sin(theta), 0 * theta], 1)
    up = np.tile([0.0, 0.0, 1.0], (num, 1))
    centers = np.stack([radius * np.cos(theta), radius * np.sin(theta),
                        np.full(num, height)], 1)
    rep = lambda a: np.repeat(a[None], env, 0)  # noqa: E731
    return SimpleNamespace(centers=rep(centers), normals=rep(tangent), laterals=rep(lateral),
                           ups=rep(up), half_size=np.full((env, num), 0.75),
                           num_gates=np.full(env, num), course_length=np.full(env, 10 * num))


def circle_truth(t: np.ndarray, radius: float = 6.0, speed: float = 6.0,
                 height: float = 1.5) -> dict:
    """The true state at times ``t`` (T,) of a level drone circling at ``speed``, facing
    along the circle, and its noise-free IMU (constant in the body frame)."""
    w = speed / radius
    th = w * t
    position = np.stack([radius * np.cos(th), radius * np.sin(th), np.full_like(t, height)], 1)
    velocity = np.stack([-speed * np.sin(th), speed * np.cos(th), 0 * t], 1)
    rpy = np.stack([0 * t, 0 * t, th + np.pi / 2], 1)
    return {"position": position, "velocity": velocity, "quaternion": euler_to_quat(rpy),
            "specific_force": np.array([0.0, speed * w, GRAVITY]),
            "gyro": np.array([0.0, 0.0, w]), "angle": th}


def hover_truth(t: np.ndarray, position=(0.0, 0.0, 1.5), yaw: float = 0.0) -> dict:
    n = len(t)
    rpy = np.zeros((n, 3))
    rpy[:, 2] = yaw
    return {"position": np.tile(position, (n, 1)), "velocity": np.zeros((n, 3)),
            "quaternion": euler_to_quat(rpy), "specific_force": np.array([0.0, 0.0, GRAVITY]),
            "gyro": np.zeros(3), "angle": np.zeros(n)}


def frame_pixels(track, rows, gates, position, quaternion, camera, rng, pixel_noise=1.0):
    """World corners (n, 8, 3), measured pixels (n, 8, 2) and visibility of ``gates``
    (n, 2) seen from the true poses."""
    corners = gate_corners(track, rows, gates).reshape(len(rows), -1, 3)
    rot = quat_to_rotmat(quaternion)
    body = np.einsum("nji,nkj->nki", rot, corners - position[:, None])
    uv, inside = project(body, camera)
    uv = uv + rng.normal(0.0, pixel_noise, uv.shape)
    return corners, uv, inside


def make_filter(num, config=None, camera=None, history=1):
    config = config or EstimatorConfig()
    camera = camera or CameraConfig()
    return GateCornerESKF(num, config, CameraModel.from_configs(camera, config), DT, history)


def start_with_prior_error(est: GateCornerESKF, truth: dict, rng) -> None:
    """Start every env at the true start pose moved by an error drawn from the prior."""
    n = est.x.shape[0]
    ids = np.arange(n)
    est.start(ids, np.tile(truth["position"][0], (n, 1)),
              np.tile(truth["quaternion"][0], (n, 1)), np.tile(truth["velocity"][0], (n, 1)),
              np.tile(truth["gyro"], (n, 1)))
    chol = np.linalg.cholesky(initial_covariance(est.config, 1)[0])
    err = rng.normal(size=(n, 15)) @ chol.T
    err[:, 9:] = 0.0  # the biases start at zero: their error is the true bias
    est.x[:] = inject(est.x, err)
