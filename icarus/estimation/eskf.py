"""The error-state Kalman filter as functions of batched arrays (env index first).

Nominal state ``x`` (N, 16), packed as ``STATE``: position and velocity (world, m and
m/s), attitude quaternion (scalar-first, body FLU -> world), accelerometer bias and
gyro bias (body). Error state (N, 15), ``ERROR``: ``dp, dv, dtheta, dba, dbg``, the
attitude error a body-frame rotation vector: ``R = R_hat Exp(dtheta)``.

- ``predict`` integrates the IMU (specific force ``f``, body rate ``w``, both as read,
  biases subtracted): ``R <- R Exp(w dt)``, ``a = R_mid f + g``, ``p <- p + v dt + a
  dt^2 / 2``, ``v <- v + a dt``, and carries ``P`` through the error dynamics
  ``dv' = -R [f]x dtheta - R dba``, ``dtheta' = -[w]x dtheta - dbg``.
- ``corner_update`` corrects with the pixels of gate corners whose world positions are
  known (the gate map): an iterated EKF update on the reprojection residuals, each
  corner reweighted by a robust kernel of its Mahalanobis distance under the
  innovation covariance, so a corner of another gate or a wild detection loses its
  weight instead of pulling the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import body_to_optical
from ..dynamics.reference import integrate_body_rate, quat_multiply
from ..state import GRAVITY, quat_to_rotmat

STATE = {"position": slice(0, 3), "velocity": slice(3, 6), "quaternion": slice(6, 10),
         "accel_bias": slice(10, 13), "gyro_bias": slice(13, 16)}
ERROR = {"position": slice(0, 3), "velocity": slice(3, 6), "attitude": slice(6, 9),
         "accel_bias": slice(9, 12), "gyro_bias": slice(12, 15)}
STATE_DIM, ERROR_DIM = 16, 15
_G = np.array([0.0, 0.0, -GRAVITY])
_MIN_DEPTH = 0.05  # m in front of the camera, as the camera model's


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: skew(a) @ b == a x b."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors -> (N, 4) scalar-first quaternions."""
    angle = np.linalg.norm(rotvec, axis=1, keepdims=True)
    axis = rotvec / np.maximum(angle, 1e-300)
    return np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], axis=1)


def rotvec_between(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """(N, 3) the body-frame rotation vector ``d`` with ``q1 = q0 Exp(d)``."""
    conj = q0 * np.array([1.0, -1.0, -1.0, -1.0])
    rel = quat_multiply(conj, q1)
    rel = np.where(rel[:, :1] < 0, -rel, rel)  # the short way round
    vec = rel[:, 1:]
    norm = np.linalg.norm(vec, axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, rel[:, :1])
    return vec * np.where(norm > 1e-12, angle / np.maximum(norm, 1e-300), 2.0)


def inject(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """``x (+) dx``: the nominal states moved by error states (N, 15)."""
    out = x.copy()
    S, E = STATE, ERROR
    for name in ("position", "velocity", "accel_bias", "gyro_bias"):
        out[:, S[name]] += dx[:, E[name]]
    q = quat_multiply(x[:, S["quaternion"]], quat_from_rotvec(dx[:, E["attitude"]]))
    out[:, S["quaternion"]] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


def difference(x: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """``x (-) x0``: the error states (N, 15) that take ``x0`` to ``x``."""
    S, E = STATE, ERROR
    out = np.empty((x.shape[0], ERROR_DIM))
    for name in ("position", "velocity", "accel_bias", "gyro_bias"):
        out[:, E[name]] = x[:, S[name]] - x0[:, S[name]]
    out[:, E["attitude"]] = rotvec_between(x0[:, S["quaternion"]], x[:, S["quaternion"]])
    return out


def initial_state(position: np.ndarray, quaternion: np.ndarray,
                  velocity: np.ndarray | None = None) -> np.ndarray:
    """(N, 16) nominal states at a pose, at rest unless ``velocity``, biases zero."""
    x = np.zeros((position.shape[0], STATE_DIM))
    x[:, STATE["position"]] = position
    x[:, STATE["quaternion"]] = quaternion
    if velocity is not None:
        x[:, STATE["velocity"]] = velocity
    return x


def process_noise(config, dt: float) -> np.ndarray:
    """(15,) the diagonal of the discrete process noise of one step of ``dt``."""
    q = np.zeros(ERROR_DIM)
    q[ERROR["position"]] = 0.25 * config.accel_noise_density ** 2 * dt ** 3
    q[ERROR["velocity"]] = config.accel_noise_density ** 2 * dt
    q[ERROR["attitude"]] = config.gyro_noise_density ** 2 * dt
    q[ERROR["accel_bias"]] = config.accel_bias_walk ** 2 * dt
    q[ERROR["gyro_bias"]] = config.gyro_bias_walk ** 2 * dt
    return q


def predict(x: np.ndarray, P: np.ndarray, specific_force: np.ndarray, gyro: np.ndarray,
            dt: float, q_diag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One IMU step: (N, 16) states and (N, 15, 15) covariances, read ``specific_force``
    (N, 3, body, the mean over the step) and ``gyro`` (N, 3, body, the step's mean rate)."""
    S, E = STATE, ERROR
    f = specific_force - x[:, S["accel_bias"]]
    w = gyro - x[:, S["gyro_bias"]]
    q0 = x[:, S["quaternion"]]
    q_mid = integrate_body_rate(q0, w, dt / 2)
    q1 = integrate_body_rate(q0, w, dt)
    r_mid = quat_to_rotmat(q_mid)
    accel = np.einsum("nij,nj->ni", r_mid, f) + _G
    out = x.copy()
    v0 = x[:, S["velocity"]]
    out[:, S["position"]] = x[:, S["position"]] + v0 * dt + 0.5 * accel * dt * dt
    out[:, S["velocity"]] = v0 + accel * dt
    out[:, S["quaternion"]] = q1
    n = x.shape[0]
    phi = np.broadcast_to(np.eye(ERROR_DIM), (n, ERROR_DIM, ERROR_DIM)).copy()
    eye3 = np.eye(3)
    r_f = r_mid @ skew(f)  # (N, 3, 3)
    p, v, th, ba, bg = (E[k] for k in ("position", "velocity", "attitude", "accel_bias",
                                       "gyro_bias"))
    phi[:, p, v] = eye3 * dt
    phi[:, p, th] = -0.5 * r_f * dt * dt
    phi[:, p, ba] = -0.5 * r_mid * dt * dt
    phi[:, v, th] = -r_f * dt
    phi[:, v, ba] = -r_mid * dt
    phi[:, th, th] = np.transpose(quat_to_rotmat(quat_from_rotvec(w * dt)), (0, 2, 1))
    phi[:, th, bg] = -eye3 * dt
    P1 = phi @ P @ np.transpose(phi, (0, 2, 1))
    P1[:, np.arange(ERROR_DIM), np.arange(ERROR_DIM)] += q_diag
    return out, 0.5 * (P1 + np.transpose(P1, (0, 2, 1)))


@dataclass
class CameraModel:
    """What the filter believes of the camera: intrinsics and the body-to-optical rows."""

    fx: float
    fy: float
    cx: float
    cy: float
    optical: np.ndarray  # (3, 3) rows: optical right, down, forward in the body frame

    @classmethod
    def from_configs(cls, camera, estimator) -> CameraModel:
        """The env camera's figures, overridden by the estimator config's where set."""
        pick = {k: getattr(estimator, k) if getattr(estimator, k) is not None
                else getattr(camera, k) for k in ("fx", "fy", "cx", "cy", "tilt_deg")}
        return cls(pick["fx"], pick["fy"], pick["cx"], pick["cy"],
                   body_to_optical(pick["tilt_deg"]))


def project_corners(x: np.ndarray, corners_world: np.ndarray, camera: CameraModel
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Predicted pixels (N, K, 2), their Jacobians (N, K, 2, 15) with respect to the error
    state, and (N, K) in-front flags of world corners (N, K, 3) seen from states ``x``."""
    rot = quat_to_rotmat(x[:, STATE["quaternion"]])
    rel = corners_world - x[:, None, STATE["position"]]
    body = np.einsum("nji,nkj->nki", rot, rel)  # R^T (c - p)
    opt = body @ camera.optical.T
    depth = opt[..., 2]
    front = depth > _MIN_DEPTH
    z = np.where(front, depth, 1.0)
    uv = np.stack([camera.fx * opt[..., 0] / z + camera.cx,
                   camera.fy * opt[..., 1] / z + camera.cy], axis=-1)
    j_opt = np.zeros(depth.shape + (2, 3))
    j_opt[..., 0, 0] = camera.fx / z
    j_opt[..., 0, 2] = -camera.fx * opt[..., 0] / z ** 2
    j_opt[..., 1, 1] = camera.fy / z
    j_opt[..., 1, 2] = -camera.fy * opt[..., 1] / z ** 2
    j_body = j_opt @ camera.optical  # (N, K, 2, 3)
    jac = np.zeros(depth.shape + (2, ERROR_DIM))
    jac[..., ERROR["position"]] = -j_body @ np.transpose(rot, (0, 2, 1))[:, None]
    jac[..., ERROR["attitude"]] = j_body @ skew(body)
    return uv, jac, front


def robust_weight(distance: np.ndarray, kernel: str, scale: float, gate: float) -> np.ndarray:
    """Weights in (0, 1] of normalized residuals (Huber or Cauchy); 0 beyond ``gate``."""
    if kernel == "huber":
        w = np.minimum(1.0, scale / np.maximum(distance, 1e-12))
    else:
        w = 1.0 / (1.0 + (distance / scale) ** 2)
    return np.where(distance > gate, 0.0, w)


def corner_update(x: np.ndarray, P: np.ndarray, corners_world: np.ndarray,
                  pixels: np.ndarray, visible: np.ndarray, camera: CameraModel, config
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Correct states (N, 16) and covariances (N, 15, 15) with measured ``pixels``
    (N, K, 2) of known world ``corners_world`` (N, K, 3) where ``visible`` (N, K).

    Rows with fewer than ``config.min_corners`` usable corners are left as they are.
    Returns the new states, covariances and the (N, K) weights the corners got."""
    n, k = visible.shape
    sigma2 = config.pixel_sigma ** 2
    uv, jac, front = project_corners(x, corners_world, camera)
    used = visible & front
    use_row = used.sum(axis=1) >= config.min_corners
    weights = np.zeros((n, k))
    if not use_row.any():
        return x, P, weights
    rows = np.flatnonzero(use_row)
    x0, P0, m = x[rows], P[rows], used[rows]
    H = np.where(m[..., None, None], jac[rows], 0.0).reshape(len(rows), 2 * k, ERROR_DIM)
    r = np.where(m[..., None], pixels[rows] - uv[rows], 0.0)  # (n, K, 2)
    # weights from the prior innovation: the 2x2 block of each corner in H P H^T + R
    S = H @ P0 @ np.transpose(H, (0, 2, 1))
    blocks = S.reshape(len(rows), k, 2, k, 2)[:, np.arange(k), :, np.arange(k), :]
    blocks = np.transpose(blocks, (1, 0, 2, 3)) + sigma2 * np.eye(2)
    dist = np.sqrt(np.einsum("nki,nkij,nkj->nk", r, np.linalg.inv(blocks), r))
    w = np.where(m, robust_weight(dist, config.robust_kernel, config.kernel_scale,
                                  config.outlier_gate), 0.0)
    weights[rows] = w
    r_diag = np.repeat(sigma2 / np.maximum(w, 1e-9), 2, axis=1)  # (n, 2K)
    Rm = np.zeros((len(rows), 2 * k, 2 * k))
    Rm[:, np.arange(2 * k), np.arange(2 * k)] = r_diag
    xi, e = x0, np.zeros((len(rows), ERROR_DIM))
    for it in range(config.iterations):
        if it:  # relinearize at the iterate
            uv_i, jac_i, front_i = project_corners(xi, corners_world[rows], camera)
            mi = m & front_i
            H = np.where(mi[..., None, None], jac_i, 0.0).reshape(len(rows), 2 * k,
                                                                  ERROR_DIM)
            r = np.where(mi[..., None], pixels[rows] - uv_i, 0.0)
            e = difference(xi, x0)
        S = H @ P0 @ np.transpose(H, (0, 2, 1)) + Rm
        K = np.linalg.solve(S, H @ P0).transpose(0, 2, 1)  # P H^T S^-1 (S, P symmetric)
        innov = r.reshape(len(rows), 2 * k) + np.einsum("nij,nj->ni", H, e)
        xi = inject(x0, np.einsum("nij,nj->ni", K, innov))
    ikh = np.eye(ERROR_DIM) - K @ H
    P1 = ikh @ P0 @ np.transpose(ikh, (0, 2, 1)) + K @ Rm @ np.transpose(K, (0, 2, 1))
    x_out, P_out = x.copy(), P.copy()
    x_out[rows] = xi
    P_out[rows] = 0.5 * (P1 + np.transpose(P1, (0, 2, 1)))
    return x_out, P_out, weights
