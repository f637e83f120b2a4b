"""Rate controllers: body-rate command to the angular acceleration asked of the motors.

Both loops cancel the gyroscopic coupling of Euler's equation
``J dw/dt = tau - w x (J w)``: the torque asked of the mixer is

    tau = J alpha + w x (J w)

so without saturation the body's angular acceleration is ``alpha``:

- ``first_order``: ``alpha = Kp (w_des - w)``, so ``dw/dt = Kp (w_des - w)``
  exactly on each axis (time constant ``1 / Kp``);
- ``pid``: ``alpha = Kp e + Ki int(e) dt - Kd d(w_f)/dt`` with ``e = w_des - w``,
  the integral clamped to ``+- rate_integral_limit`` (anti-windup) and the D
  term on the measurement (no kick on a setpoint step), through a first-order
  low-pass filter ``w_f`` of the gyro with cut-off ``rate_derivative_cutoff_hz``.
  This is the structure Betaflight and the Crazyflie firmware run (their
  gains are torque-scaled; these are acceleration-scaled: multiply by ``J``).
"""

from __future__ import annotations

import numpy as np

_NEXT, _AFTER_NEXT = [1, 2, 0], [2, 0, 1]  # cyclic axis indices of a cross product


def gyroscopic_torque(omega: np.ndarray, inertia: np.ndarray,
                      inertia_cross: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) ``w x (J w)`` for principal (diagonal) inertias ``J`` (N, 3).

    ``inertia_cross``: ``inertia_cross_terms(inertia)``, precomputed by callers in a loop."""
    if inertia_cross is None:
        inertia_cross = inertia_cross_terms(inertia)
    return omega[:, _NEXT] * omega[:, _AFTER_NEXT] * inertia_cross


def inertia_cross_terms(inertia: np.ndarray) -> np.ndarray:
    """(N, 3) ``(Jz - Jy, Jx - Jz, Jy - Jx)``: the factors of ``w x (J w)``."""
    return inertia[:, _AFTER_NEXT] - inertia[:, _NEXT]


class PidRateLoop:
    """Per-drone integrator and gyro filter of the PID rate loop."""

    def __init__(self, num: int, dt: float, cutoff_hz: np.ndarray):
        self.dt = dt
        self._inv_dt = 1.0 / dt
        self.integral = np.zeros((num, 3))
        self.filtered = np.zeros((num, 3))
        self.beta = -np.expm1(-2.0 * np.pi * np.asarray(cutoff_hz) * dt)  # (N, 1)

    def reset(self, env_ids: np.ndarray, omega: np.ndarray) -> None:
        self.integral[env_ids] = 0.0
        self.filtered[env_ids] = omega

    def accel(self, rate_cmd: np.ndarray, omega: np.ndarray, kp: np.ndarray, ki: np.ndarray,
              kd: np.ndarray, limit: np.ndarray) -> np.ndarray:
        error = rate_cmd - omega
        self.integral += error * self.dt
        np.minimum(np.maximum(self.integral, -limit, out=self.integral), limit,
                   out=self.integral)
        change = self.beta * (omega - self.filtered)  # filter step = its derivative * dt
        self.filtered += change
        accel = kp * error
        accel += ki * self.integral
        accel -= kd * (change * self._inv_dt)
        return accel
