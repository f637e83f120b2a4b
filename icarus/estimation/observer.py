"""``EstimatingObserver``: a state observation (``race39``, ``gate_frame``, ``gate_pose``)
filled from the estimator's state instead of the truth (``[env] state_source =
"estimate"``), so a pilot trained on the truth flies on the estimate unchanged.

It sits between the env's sensors and the state observer, and reads only what a
competition pilot gets:

- the IMU as the env's readings give it (its noise and bias included);
- camera frames at ``[env.camera] rate_hz``: the corners of the active gate and the one
  after (the race status says which) through the camera model, with its pixel noise and
  dropouts, arriving ``latency`` after capture (rounded to control periods, as the
  deployable observation's);
- the race status (gate passages so far, the active gate index) and the gate map (the
  track's gates).

The true state is read twice, and never by the filter: to take the camera's pictures
(where the corners really are) and to score the estimate (``episode_errors``: what
``icarus eval`` reports as ``metrics.estimator``).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ..camera import corner_features
from ..observation import DEPLOYABLE_GATES
from ..state import DroneState, euler_to_quat, quat_to_rotmat
from .eskf import CameraModel, rotvec_between
from .filter import GateCornerESKF, gyro_end_weight
from .gate_map import gate_corners, seen_gates, start_pose_guess

CORNERS = 4 * DEPLOYABLE_GATES


def frame_due(steps: np.ndarray, rate_hz: float, control_hz: float) -> np.ndarray:
    """Whether a camera frame is captured at control step ``steps`` (the frame clock of the
    deployable observation: a frame at step 0, then whenever the camera's clock ticks)."""
    rate = rate_hz / control_hz
    return (steps == 0) | (np.floor(steps * rate) > np.floor((steps - 1) * rate))


def _gyro_end_weight(config: Any) -> np.ndarray:
    """(3,) the config's gyro_end_weight, else the drone's first-order rate loop's."""
    if config.estimator.gyro_end_weight is not None:
        return np.full(3, config.estimator.gyro_end_weight)
    from ..drone import resolve_drone

    drone = resolve_drone(config.drone)
    if drone.rate_controller != "first_order":
        return np.full(3, 0.5)
    return gyro_end_weight(np.asarray(drone.rate_gain), 1.0 / config.control_hz)


class EstimatingObserver:
    """A ``StateObserver`` fed the filter's state; the env sees its ``dim`` and ``layout``.

    ``shadow``: the filter runs and is scored, but the pilot reads the truth (the
    estimator measured along flights it does not steer: benchmarks/estimator.py)."""

    def __init__(self, inner: Any, config: Any, num_envs: int, max_steps: int,
                 shadow: bool = False):
        self.inner, self.dim, self.layout = inner, inner.dim, inner.layout
        self.shadow = shadow
        cam, est = config.camera, config.estimator
        self.camera, self.control_hz = cam, config.control_hz
        self.latency_steps = int(round(cam.latency * config.control_hz))
        believed = cam.latency if est.latency is None else est.latency
        self.believed_latency_steps = int(round(believed * config.control_hz))
        self.filter = GateCornerESKF(num_envs, est, CameraModel.from_configs(cam, est),
                                     1.0 / config.control_hz,
                                     history=self.believed_latency_steps + 1)
        self.filter.gyro_end_weight = _gyro_end_weight(config)
        n, ring = num_envs, self.latency_steps + 1
        self._ring_corners = np.zeros((n, ring, CORNERS, 3))
        self._ring_pixels = np.zeros((n, ring, CORNERS, 2))
        self._ring_visible = np.zeros((n, ring, CORNERS), dtype=bool)
        self._ring_step = np.full((n, ring), -1, dtype=np.int64)
        self._last_step = np.full(n, -1, dtype=np.int64)
        self._in_view = np.zeros(n, dtype=bool)
        length = max_steps + 1
        self._errors = np.zeros((n, length, 3), dtype=np.float32)  # position, velocity, angle
        self._view = np.zeros((n, length), dtype=bool)
        self._finished: dict[int, dict[str, np.ndarray]] = {}

    # --- the Observer protocol -------------------------------------------------------

    def reset(self, ids: np.ndarray) -> None:
        """Envs ``ids`` start anew: keep the errors of the episode they finished."""
        for i in np.asarray(ids, dtype=np.int64):
            last = int(self._last_step[i])
            if last >= 0:
                self._finished[int(i)] = {
                    "errors": self._errors[i, :last + 1].copy(),
                    "in_view": self._view[i, :last + 1].copy()}
        self._last_step[ids] = -1
        self._ring_step[ids] = -1
        self._in_view[ids] = False
        self.inner.reset(ids)

    def observe(self, readings: Any, out: np.ndarray) -> np.ndarray:
        r = readings
        rows, steps = r.rows, r.steps
        fresh = steps == 0
        fresh &= self._last_step[rows] != 0  # a second look at step 0 starts nothing
        advance = (steps > self._last_step[rows]) & ~fresh
        if fresh.any():
            self._start(r, np.flatnonzero(fresh))
        if advance.any():
            k = np.flatnonzero(advance)
            self.filter.propagate(rows[k], r.specific_force[k], r.gyro[k])
        moved = np.flatnonzero(fresh | advance)
        self._last_step[rows[moved]] = steps[moved]
        if moved.size:
            self._camera(r, moved)
            self._score(r, moved)
        if self.shadow:
            return self.inner.observe(r, out)
        f = self.filter
        ids = rows
        state = DroneState(f.position(ids).copy(), f.quaternion(ids).copy(),
                           f.velocity(ids).copy(), r.gyro - f.gyro_bias(ids))
        return self.inner.observe(replace(r, state=state, rotmat=quat_to_rotmat(
            state.quaternion), rpy=None), out)

    # --- the parts ------------------------------------------------------------------

    def _start(self, r: Any, k: np.ndarray) -> None:
        """The filter of rows ``k`` starts where the env's rules start a drone."""
        rows = r.rows[k]
        position, yaw = start_pose_guess(r.track, rows, r.course_index[k])
        rpy = np.zeros((k.size, 3))
        rpy[:, 2] = yaw
        self.filter.start(rows, position, euler_to_quat(rpy), gyro=r.gyro[k])

    def _camera(self, r: Any, k: np.ndarray) -> None:
        """Capture the frames due at rows ``k``'s step; apply those arriving now."""
        rows, steps, cam = r.rows[k], r.steps[k], self.camera
        ring = self.latency_steps + 1
        shoot = frame_due(steps, cam.rate_hz, self.control_hz)
        if shoot.any():
            s = np.flatnonzero(shoot)
            ids = rows[s]
            gates = seen_gates(r.track, ids, r.course_index[k[s]], DEPLOYABLE_GATES)
            corners = gate_corners(r.track, ids, gates).reshape(ids.size, CORNERS, 3)
            true_pos, true_rot = r.state.position[k[s]], r.rotmat[k[s]]
            body = np.einsum("nji,nkj->nki", true_rot, corners - true_pos[:, None])
            feats = corner_features(body, cam, r.camera_rng)
            slot = steps[s] % ring
            self._ring_corners[ids, slot] = corners
            self._ring_pixels[ids, slot, :, 0] = feats[..., 0] * cam.cx + cam.cx
            self._ring_pixels[ids, slot, :, 1] = feats[..., 1] * cam.cy + cam.cy
            self._ring_visible[ids, slot] = feats[..., 2] > 0
            self._ring_step[ids, slot] = steps[s]
        captured = steps - self.latency_steps
        slot = np.maximum(captured, 0) % ring
        arrive = (captured >= 0) & (self._ring_step[rows, slot] == captured)
        if arrive.any():
            a = np.flatnonzero(arrive)
            ids, sl = rows[a], slot[a]
            visible = self._ring_visible[ids, sl]
            self.filter.update(ids, self._ring_corners[ids, sl], self._ring_pixels[ids, sl],
                               visible, age=self.believed_latency_steps)
            self._in_view[ids] = visible.sum(axis=1) >= self.filter.config.min_corners
            self._ring_step[ids, sl] = -1

    def _score(self, r: Any, k: np.ndarray) -> None:
        """The estimate's errors against the truth at rows ``k``'s step."""
        rows, steps, f, s = r.rows[k], r.steps[k], self.filter, r.state
        at = np.minimum(steps, self._errors.shape[1] - 1)
        self._errors[rows, at, 0] = np.linalg.norm(f.position(rows) - s.position[k], axis=1)
        self._errors[rows, at, 1] = np.linalg.norm(f.velocity(rows) - s.velocity[k], axis=1)
        self._errors[rows, at, 2] = np.linalg.norm(
            rotvec_between(s.quaternion[k], f.quaternion(rows)), axis=1)
        self._view[rows, at] = self._in_view[rows]

    def episode_errors(self, env: int) -> dict[str, np.ndarray] | None:
        """The last finished episode of env ``env``: ``errors`` (T, 3) position (m),
        velocity (m/s) and attitude (rad) errors at each control step, ``in_view`` (T,)
        whether the latest frame had a usable gate (``min_corners`` corners); None if it
        has finished none. Taking it clears it."""
        return self._finished.pop(int(env), None)
