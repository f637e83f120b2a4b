"""The X mixer: collective thrust and body torque to four motor thrusts, and saturation.

Motors in FLU body coordinates, X configuration: 0 front-left, 1 rear-left,
2 rear-right, 3 front-right; 0 and 2 spin one way, 1 and 3 the other. With
``a = arm / sqrt(2)`` and the yaw torque coefficient ``k`` the allocation is
``mixer_matrix``; its inverse has the closed form used here:

    f_i = T / 4 + s_roll_i tau_x / (4 a) + s_pitch_i tau_y / (4 a) + s_yaw_i tau_z / (4 k)

Saturation, two ways:

- plain (``airmode = false``): each motor is clipped to ``[f_idle, f_max]``
  on its own. Near full (or idle) throttle the clipped motors lose the
  torque asked of them, and the drone loses attitude authority.
- airmode (``airmode = true``): the torque part is kept and the collective
  gives way first: it is shifted so that every motor fits the range. If the
  torque part alone spans more than the range, **yaw gives way next**
  (shrunk until the motors fit), **then roll and pitch together** (scaled
  down, keeping their ratio and direction). So attitude authority is kept at
  the cost of altitude, as Betaflight's airmode does.
"""

from __future__ import annotations

import numpy as np

from ..drone import DroneParams

SIGN_ROLL = np.array([1.0, 1.0, -1.0, -1.0])  # y_i > 0 for motors 0, 1
SIGN_PITCH = np.array([-1.0, 1.0, 1.0, -1.0])  # -x_i: x_i > 0 for motors 0, 3
SIGN_YAW = np.array([1.0, -1.0, 1.0, -1.0])  # spin direction
_YAW_PLUS, _YAW_MINUS = [0, 2], [1, 3]


def mixer_matrix(params: DroneParams) -> np.ndarray:
    """(4, 4) map from motor thrusts to [collective thrust, roll, pitch, yaw torque]."""
    a = params.arm_length / np.sqrt(2.0)
    k = params.yaw_torque_coeff
    return np.stack([np.ones(4), a * SIGN_ROLL, a * SIGN_PITCH, k * SIGN_YAW])


def wrench_from_motors(motors: np.ndarray, arm: np.ndarray,
                       yaw_coeff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) collective thrust (N) and (N, 3) body torque (N m) of (N, 4) motor thrusts."""
    a = arm / np.sqrt(2.0)
    torque = np.empty((motors.shape[0], 3))
    torque[:, 0:1] = a * (motors @ SIGN_ROLL)[:, None]
    torque[:, 1:2] = a * (motors @ SIGN_PITCH)[:, None]
    torque[:, 2:3] = yaw_coeff * (motors @ SIGN_YAW)[:, None]
    return motors.sum(axis=1), torque


def mix(thrust: np.ndarray, torque: np.ndarray, arm: np.ndarray, yaw_coeff: np.ndarray,
        f_min: np.ndarray, f_max: np.ndarray, airmode: bool) -> np.ndarray:
    """(N, 4) motor setpoints in ``[f_min, f_max]`` for (N,) thrust and (N, 3) body torque."""
    quarter_arm = 4.0 * arm / np.sqrt(2.0)
    rp = (torque[:, 0:1] / quarter_arm) * SIGN_ROLL + (torque[:, 1:2] / quarter_arm) * SIGN_PITCH
    yaw = torque[:, 2:3] / (4.0 * yaw_coeff)  # (N, 1)
    collective = thrust[:, None] / 4.0
    if not airmode:
        return np.clip(collective + rp + yaw * SIGN_YAW, f_min, f_max)
    span_range = f_max - f_min  # (N, 1)
    # roll and pitch alone too much: scale them to the range (yaw is then what fits, often 0)
    span_rp = rp.max(axis=1, keepdims=True) - rp.min(axis=1, keepdims=True)
    rp = rp * np.minimum(1.0, span_range / np.maximum(span_rp, 1e-300))
    # yaw: the largest share s in [0, 1] of it that keeps the spread inside the range. Only
    # pairs of motors spinning opposite ways change spread with yaw (by 2 |yaw| s).
    plus, minus = rp[:, _YAW_PLUS], rp[:, _YAW_MINUS]
    worst = np.where(
        yaw >= 0,
        plus.max(axis=1, keepdims=True) - minus.min(axis=1, keepdims=True),
        minus.max(axis=1, keepdims=True) - plus.min(axis=1, keepdims=True),
    )
    abs_yaw = np.abs(yaw)
    share = np.clip((span_range - worst) / np.maximum(2.0 * abs_yaw, 1e-300), 0.0, 1.0)
    differential = rp + (share * yaw) * SIGN_YAW
    # the collective gives way first: shift it so every motor fits
    low = f_min - differential.min(axis=1, keepdims=True)
    high = f_max - differential.max(axis=1, keepdims=True)
    collective = np.minimum(np.maximum(collective, low), high)
    return np.clip(collective + differential, f_min, f_max)
