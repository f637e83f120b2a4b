"""``GateCornerESKF``: the batched filter with its clock and its short history.

The filter runs on the control clock: ``propagate`` once per control period with that
period's IMU reading, ``update`` whenever a camera frame arrives. A frame that arrives
``age`` periods after it was captured is applied at its capture time: the filter keeps
the posterior and the IMU sample of each of its last ``history`` periods, restores the
state of the capture period, applies the corners there and re-propagates the IMU
samples since (a frame older than the history is dropped and counted). The re-run
costs ``age`` propagations per frame, a few at racing latencies.
"""

from __future__ import annotations

import numpy as np

from .config import EstimatorConfig
from .eskf import (
    ERROR,
    ERROR_DIM,
    STATE,
    STATE_DIM,
    CameraModel,
    corner_update,
    initial_state,
    predict,
    process_noise,
)


def initial_covariance(config: EstimatorConfig, num: int) -> np.ndarray:
    """(num, 15, 15) the diagonal prior of a start pose."""
    d = np.zeros(ERROR_DIM)
    d[ERROR["position"]] = config.init_position_sigma ** 2
    d[ERROR["velocity"]] = config.init_velocity_sigma ** 2
    d[ERROR["attitude"]] = [config.init_tilt_sigma ** 2, config.init_tilt_sigma ** 2,
                            config.init_yaw_sigma ** 2]
    d[ERROR["accel_bias"]] = config.init_accel_bias_sigma ** 2
    d[ERROR["gyro_bias"]] = config.init_gyro_bias_sigma ** 2
    return np.broadcast_to(np.diag(d), (num, ERROR_DIM, ERROR_DIM)).copy()


def gyro_end_weight(rate_gain: np.ndarray, dt: float) -> np.ndarray:
    """(3,) the weight of the end reading in the mean body rate over a period of ``dt``
    when the rate follows a first-order loop of gain ``rate_gain`` (1/s) from the start
    reading to the end one: ``w(t) = c + (w0 - c) exp(-t k)``, whose mean is ``(1 - b)
    w0 + b w1`` with ``b = (1 - m) / (1 - E)``, ``E = exp(-k dt)``, ``m = (1 - E) / (k
    dt)``. A slow loop gives 0.5 (the trapezoid), a fast one nearly 1."""
    x = np.maximum(np.asarray(rate_gain, dtype=np.float64) * dt, 1e-6)
    e = np.exp(-x)
    m = (1.0 - e) / x
    return np.where(x < 1e-3, 0.5, (1.0 - m) / np.maximum(1.0 - e, 1e-12))


class GateCornerESKF:
    """``num_envs`` filters, one per env (arrays env index first)."""

    def __init__(self, num_envs: int, config: EstimatorConfig, camera: CameraModel,
                 dt: float, history: int = 1):
        self.config, self.camera, self.dt = config, camera, dt
        self.history = max(1, int(history))
        n, h = num_envs, self.history
        self.x = initial_state(np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)))
        self.P = initial_covariance(config, n)
        self.step = np.zeros(n, dtype=np.int64)  # periods since the env's start
        self._q = process_noise(config, dt)
        self._hist_x = np.zeros((n, h, STATE_DIM))
        self._hist_P = np.zeros((n, h, ERROR_DIM, ERROR_DIM))
        self._hist_imu = np.zeros((n, h, 6))  # the sample that led into each period
        self._last_gyro = np.zeros((n, 3))
        self.dropped_frames = 0  # frames older than the history
        #: (3,) weight of a period's end gyro reading in its mean rate (the start's: 1 - it)
        self.gyro_end_weight = np.full(3, 0.5)

    def start(self, ids: np.ndarray, position: np.ndarray, quaternion: np.ndarray,
              velocity: np.ndarray | None = None, gyro: np.ndarray | None = None) -> None:
        """Envs ``ids`` start at a pose (their prior from the config)."""
        self.x[ids] = initial_state(position, quaternion, velocity)
        self.P[ids] = initial_covariance(self.config, len(ids))
        self.step[ids] = 0
        self._last_gyro[ids] = 0.0 if gyro is None else gyro
        self._store(ids, np.zeros((len(ids), 6)))

    def _store(self, ids: np.ndarray, imu: np.ndarray) -> None:
        slot = self.step[ids] % self.history
        self._hist_x[ids, slot] = self.x[ids]
        self._hist_P[ids, slot] = self.P[ids]
        self._hist_imu[ids, slot] = imu

    def propagate(self, ids: np.ndarray, specific_force: np.ndarray, gyro: np.ndarray
                  ) -> None:
        """One control period for envs ``ids``: the accelerometer's mean specific force
        over it and the gyro at its end (the rate used is the mean of the period's two
        gyro readings)."""
        w = self.gyro_end_weight
        rate = (1.0 - w) * self._last_gyro[ids] + w * gyro
        self._last_gyro[ids] = gyro
        self.x[ids], self.P[ids] = predict(self.x[ids], self.P[ids], specific_force, rate,
                                           self.dt, self._q)
        self.step[ids] += 1
        self._store(ids, np.concatenate([specific_force, rate], axis=1))

    def update(self, ids: np.ndarray, corners_world: np.ndarray, pixels: np.ndarray,
               visible: np.ndarray, age: int | np.ndarray = 0) -> np.ndarray:
        """Apply the corners of frames captured ``age`` periods ago (per env or one for
        all) to envs ``ids``; returns the (len(ids), K) weights the corners got."""
        ids = np.asarray(ids, dtype=np.int64)
        ages = np.broadcast_to(np.asarray(age, dtype=np.int64), ids.shape)
        weights = np.zeros(visible.shape)
        for a in np.unique(ages):
            pick = np.flatnonzero(ages == a)
            if a >= self.history or a < 0:
                self.dropped_frames += pick.size
                continue
            ok = pick[self.step[ids[pick]] >= a]  # captured after the env's start
            self.dropped_frames += pick.size - ok.size
            if ok.size == 0:
                continue
            rows = ids[ok]
            if a == 0:
                self.x[rows], self.P[rows], weights[ok] = corner_update(
                    self.x[rows], self.P[rows], corners_world[ok], pixels[ok], visible[ok],
                    self.camera, self.config)
                self._store(rows, self._hist_imu[rows, self.step[rows] % self.history])
                continue
            now = self.step[rows].copy()
            then = now - a
            slot = then % self.history
            x, P, weights[ok] = corner_update(
                self._hist_x[rows, slot], self._hist_P[rows, slot], corners_world[ok],
                pixels[ok], visible[ok], self.camera, self.config)
            self._hist_x[rows, slot], self._hist_P[rows, slot] = x, P
            for k in range(1, a + 1):  # re-propagate the samples since the capture
                slot = (then + k) % self.history
                imu = self._hist_imu[rows, slot]
                x, P = predict(x, P, imu[:, :3], imu[:, 3:], self.dt, self._q)
                self._hist_x[rows, slot], self._hist_P[rows, slot] = x, P
            self.x[rows], self.P[rows] = x, P
        return weights

    # --- reading the estimate -------------------------------------------------------

    def position(self, ids: np.ndarray) -> np.ndarray:
        return self.x[ids, STATE["position"]]

    def velocity(self, ids: np.ndarray) -> np.ndarray:
        return self.x[ids, STATE["velocity"]]

    def quaternion(self, ids: np.ndarray) -> np.ndarray:
        return self.x[ids, STATE["quaternion"]]

    def accel_bias(self, ids: np.ndarray) -> np.ndarray:
        return self.x[ids, STATE["accel_bias"]]

    def gyro_bias(self, ids: np.ndarray) -> np.ndarray:
        return self.x[ids, STATE["gyro_bias"]]
