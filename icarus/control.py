"""From policy action to CTBR command: the interface every backend accepts.

The policy outputs ``a`` in ``[-1, 1]^4``: collective thrust, roll rate, pitch
rate, yaw rate. ``action_to_command`` maps it to a CTBR command: mass-normalized
collective thrust in ``[0, T_max/m]`` (m/s^2) and body rates in
``[-w_max, w_max]`` (rad/s). Competition simulators and real flight controllers
(Betaflight acro) accept this command as it is; physics-engine backends turn
it into motor forces with the shared drone model of ``icarus.dynamics``
(latency, rate loop, mixer, motors, drag) at every physics substep.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .drone import DroneParams

if TYPE_CHECKING:
    from .dynamics import DroneBatch
from .errors import IcarusUserError

# Command columns: mass-normalized collective thrust (m/s^2), then body rates (rad/s).
COMMAND_DIM = 4


def check_actions_finite(actions: np.ndarray) -> None:
    """Raise a clear error naming the env indices whose action is NaN or inf."""
    bad = ~np.isfinite(actions).all(axis=1)
    if bad.any():
        idx = np.flatnonzero(bad)
        shown = ", ".join(map(str, idx[:10])) + (" ..." if idx.size > 10 else "")
        raise IcarusUserError(
            f"non-finite action for env indices [{shown}] ({idx.size} of {actions.shape[0]}); "
            "the policy produced NaN or inf: check its inputs and weights"
        )


def action_to_command(actions: np.ndarray, params: DroneParams | DroneBatch) -> np.ndarray:
    """(N, 4) actions in [-1, 1] (clipped) -> (N, 4) CTBR commands.

    ``params``: one drone, or a ``DroneBatch`` (each env's own thrust range: the same
    throttle gives a drone with more thrust more acceleration)."""
    a = np.clip(actions, -1.0, 1.0)
    command = np.empty(a.shape, dtype=np.float64)
    command[:, 0] = (a[:, 0] + 1.0) * 0.5 * np.reshape(params.max_collective_accel, -1)
    command[:, 1:] = a[:, 1:] * np.asarray(params.max_body_rate)
    return command


def command_to_action(command: np.ndarray, params: DroneParams) -> np.ndarray:
    """Inverse of ``action_to_command`` (clipped to [-1, 1]); used by scripted pilots."""
    action = np.empty(command.shape, dtype=np.float64)
    action[:, 0] = command[:, 0] / params.max_collective_accel * 2.0 - 1.0
    action[:, 1:] = command[:, 1:] / np.asarray(params.max_body_rate)
    return np.clip(action, -1.0, 1.0)
