"""Motors: first-order response, rising and falling apart, between idle and full thrust.

Each motor's thrust ``f`` follows its setpoint ``u`` (already clipped to
``[f_idle, f_max]`` by the mixer) as ``df/dt = (u - f) / tau``, with
``tau = motor_time_constant`` while spinning up and
``motor_time_constant_down`` while spinning down, discretized exactly over
a physics step: ``f += (1 - exp(-dt / tau)) (u - f)``. ``tau = 0`` follows
the setpoint at once. A motor step therefore reaches 63.2 % of its change
after one time constant, in both directions.
"""

from __future__ import annotations

import numpy as np


def lag_factor(tau: np.ndarray, dt: float) -> np.ndarray:
    """``1 - exp(-dt / tau)`` (1 where ``tau`` is 0)."""
    tau = np.asarray(tau, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return np.where(tau > 0, -np.expm1(-dt / np.where(tau > 0, tau, 1.0)), 1.0)


def motor_step(thrust: np.ndarray, setpoint: np.ndarray, alpha_up: np.ndarray,
               alpha_down: np.ndarray) -> None:
    """Advance (N, 4) motor thrusts one physics step toward ``setpoint``, in place."""
    change = setpoint - thrust
    thrust += np.where(change > 0, alpha_up, alpha_down) * change
