"""From policy action to motor thrusts: the CTBR interface and the rate loop.

The policy outputs ``a`` in ``[-1, 1]^4``: collective thrust, roll rate, pitch
rate, yaw rate. ``action_to_command`` maps it to a CTBR command: mass-normalized
collective thrust in ``[0, T_max/m]`` (m/s^2) and body rates in
``[-w_max, w_max]`` (rad/s). Competition simulators and real flight controllers
(Betaflight acro) accept this command as it is; physics-engine backends close
the rate loop with ``RateController`` at every physics substep:

    tau = J Kp (w_des - w) + w x (J w)

The second term cancels the gyroscopic coupling of Euler's equation
``J dw/dt = tau - w x (J w)``, so the closed loop is ``dw/dt = Kp (w_des - w)``
on each axis (feedback linearization). The torque and collective thrust are
mixed to four motors in X configuration, clipped to ``[0, f_max]`` and passed
through an optional first-order motor lag; the wrench the body receives is
recomputed from the clipped motor thrusts, so saturation is physical.
"""

from __future__ import annotations

import numpy as np

from .drone import DroneParams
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


def action_to_command(actions: np.ndarray, params: DroneParams) -> np.ndarray:
    """(N, 4) actions in [-1, 1] (clipped) -> (N, 4) CTBR commands."""
    a = np.clip(actions, -1.0, 1.0)
    command = np.empty(a.shape, dtype=np.float64)
    command[:, 0] = (a[:, 0] + 1.0) * 0.5 * params.max_collective_accel
    command[:, 1:] = a[:, 1:] * np.asarray(params.max_body_rate)
    return command


def command_to_action(command: np.ndarray, params: DroneParams) -> np.ndarray:
    """Inverse of ``action_to_command`` (clipped to [-1, 1]); used by scripted pilots."""
    action = np.empty(command.shape, dtype=np.float64)
    action[:, 0] = command[:, 0] / params.max_collective_accel * 2.0 - 1.0
    action[:, 1:] = command[:, 1:] / np.asarray(params.max_body_rate)
    return np.clip(action, -1.0, 1.0)


def mixer_matrix(params: DroneParams) -> np.ndarray:
    """(4, 4) map from motor thrusts to [collective thrust, roll, pitch, yaw torque].

    Motors in FLU body coordinates, X configuration: 0 front-left, 1 rear-left,
    2 rear-right, 3 front-right; 0 and 2 spin one way, 1 and 3 the other.
    """
    a = params.arm_length / np.sqrt(2.0)
    k = params.yaw_torque_coeff
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [a, a, -a, -a],  # roll: sum of y_i f_i
            [-a, a, a, -a],  # pitch: -sum of x_i f_i
            [k, -k, k, -k],  # yaw: rotor reaction torques
        ]
    )


_NEXT, _AFTER_NEXT = [1, 2, 0], [2, 0, 1]  # cyclic axis indices of a cross product


class RateController:
    """Batched body-rate loop, X mixer, motor clipping and optional motor lag.

    One instance per backend, stepped at the physics rate ``dt``.
    """

    def __init__(self, params: DroneParams, num_envs: int, dt: float):
        if not dt > 0:
            raise IcarusUserError(f"controller time step must be > 0 s, got {dt}")
        self.params = params
        self.num_envs = num_envs
        self.dt = dt
        self.inertia = np.asarray(params.inertia, dtype=np.float64)
        self.gain = np.asarray(params.rate_gain, dtype=np.float64)
        self.allocation = mixer_matrix(params)
        self.allocation_inv = np.linalg.inv(self.allocation)
        self._allocation_inv_t = np.ascontiguousarray(self.allocation_inv.T)
        self._allocation_t = np.ascontiguousarray(self.allocation.T)
        self._inertia_gain = self.inertia * self.gain
        self._inertia_cross = self.inertia[_AFTER_NEXT] - self.inertia[_NEXT]
        self.max_motor_thrust = params.max_motor_thrust
        tau = params.motor_time_constant
        self.lag_alpha = 1.0 if tau == 0 else 1.0 - np.exp(-dt / tau)
        self.motor_thrust = np.full((num_envs, 4), params.mass * 9.81 / 4.0)

    def reset(self, env_ids: np.ndarray) -> None:
        """Motors of ``env_ids`` restart at hover thrust."""
        self.motor_thrust[env_ids] = self.params.mass * 9.81 / 4.0

    def motor_commands(self, command: np.ndarray, omega_body: np.ndarray) -> np.ndarray:
        """(N, 4) clipped motor thrust setpoints (N) for CTBR ``command``."""
        wrench = np.empty((command.shape[0], 4))
        wrench[:, 0] = command[:, 0] * self.params.mass
        # w x (J w) for a principal (diagonal) J: ((Jz-Jy) wy wz, (Jx-Jz) wz wx, (Jy-Jx) wx wy)
        gyroscopic = omega_body[:, _NEXT] * omega_body[:, _AFTER_NEXT] * self._inertia_cross
        wrench[:, 1:] = self._inertia_gain * (command[:, 1:] - omega_body) + gyroscopic
        motors = wrench @ self._allocation_inv_t
        np.maximum(motors, 0.0, out=motors)
        return np.minimum(motors, self.max_motor_thrust, out=motors)

    def step(self, command: np.ndarray, omega_body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance the motors one physics step; return thrust (N,) N and torque (N, 3) N m.

        Both are what the clipped (and lagged) motors actually produce, in the body frame.
        """
        setpoint = self.motor_commands(command, omega_body)
        if self.lag_alpha == 1.0:
            self.motor_thrust[:] = setpoint
        else:
            self.motor_thrust += self.lag_alpha * (setpoint - self.motor_thrust)
        wrench = self.motor_thrust @ self._allocation_t
        return wrench[:, 0], wrench[:, 1:]
