"""The pilot's sensors as it reads them: the IMU's specific force and gyro with white
noise and per-episode bias, drawn from the sensor stream (pure functions of arrays)."""

from __future__ import annotations

from typing import Any

import numpy as np


def imu_readings(specific_force: np.ndarray, gyro: np.ndarray, std: np.ndarray,
                 bias: np.ndarray, cfg: Any, draws: dict[str, np.ndarray],
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(specific force, gyro), (n, 3) each, as the IMU reads them: the true values plus
    white noise of ``std`` (n, 2: accelerometer, gyro; noise is drawn where ``cfg`` sets
    it or the episode's randomization ``draws`` do) and the episode's ``bias`` (n, 6:
    accelerometer xyz, gyro xyz; where drawn)."""
    if cfg.imu_accel_noise > 0 or "imu_accel_noise" in draws:
        specific_force = specific_force + rng.normal(0.0, 1.0, specific_force.shape) * std[:, :1]
    if cfg.imu_gyro_noise > 0 or "imu_gyro_noise" in draws:
        gyro = gyro + rng.normal(0.0, 1.0, gyro.shape) * std[:, 1:]
    if "imu_accel_bias" in draws or "imu_gyro_bias" in draws:
        specific_force = specific_force + bias[:, :3]
        gyro = gyro + bias[:, 3:]
    return specific_force, gyro
