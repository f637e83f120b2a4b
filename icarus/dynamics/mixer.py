"""The X mixer: collective thrust and body torque to four motor thrusts, and saturation.

Motors in FLU body coordinates, X configuration: 0 front-left, 1 rear-left,
2 rear-right, 3 front-right; 0 and 2 spin one way, 1 and 3 the other. With
``a = arm / sqrt(2)`` and the yaw torque coefficient ``k`` the allocation is
``mixer_matrix``; its inverse is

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


def allocation(arm: np.ndarray, yaw_coeff: np.ndarray) -> np.ndarray:
    """(N, 4, 4) ``mixer_matrix`` of each drone from (N, 1) arms and yaw coefficients."""
    a = arm[:, 0] / np.sqrt(2.0)
    k = yaw_coeff[:, 0]
    ones = np.ones_like(a)
    return np.stack([np.outer(ones, np.ones(4)), np.outer(a, SIGN_ROLL),
                     np.outer(a, SIGN_PITCH), np.outer(k, SIGN_YAW)], axis=1)


def wrench_from_motors(motors: np.ndarray, arm: np.ndarray,
                       yaw_coeff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) collective thrust (N) and (N, 3) body torque (N m) of (N, 4) motor thrusts."""
    wrench = np.einsum("nij,nj->ni", allocation(arm, yaw_coeff), motors)
    return wrench[:, 0], wrench[:, 1:]


def saturate(motors: np.ndarray, f_min: np.ndarray, f_max: np.ndarray,
             airmode: bool) -> np.ndarray:
    """(N, 4) unclipped motor thrusts (the exact inverse of the mixer) into ``[f_min, f_max]``
    ((N, 1) bounds), in place: each motor clipped, or airmode's shares first.

    Airmode in closed form for the X layout: writing ``r``, ``p``, ``y`` for the roll, pitch
    and yaw shares of one motor and ``c`` for the collective, the motors are
    ``c + (r-p, r+p, p-r, -r-p) + (y, -y, y, -y)``: roll and pitch spread them by
    ``2 (|r| + |p|)``, yaw adds ``2 |y|``. Airmode changes nothing for a drone whose
    motors all fit, so it runs only when some drone's motors do not.
    """
    if airmode and ((motors < f_min).any() or (motors > f_max).any()):
        m0, m1, m2, m3 = motors.T
        minus, plus = (m0 - m2) / 2.0, (m1 - m3) / 2.0
        y = (m0 + m2 - m1 - m3) / 4.0
        collective = (m0 + m1 + m2 + m3) / 4.0
        minus, plus, y, collective = _airmode(minus, plus, y, collective, f_min[:, 0],
                                              f_max[:, 0])
        motors[:, 0] = collective + minus + y
        motors[:, 1] = collective + plus - y
        motors[:, 2] = collective - minus + y
        motors[:, 3] = collective - plus - y
    return np.minimum(np.maximum(motors, f_min, out=motors), f_max, out=motors)


def mix(thrust: np.ndarray, torque: np.ndarray, arm: np.ndarray, yaw_coeff: np.ndarray,
        f_min: np.ndarray, f_max: np.ndarray, airmode: bool) -> np.ndarray:
    """(N, 4) motor setpoints in ``[f_min, f_max]`` for (N,) thrust and (N, 3) body torque
    (``arm``, ``yaw_coeff``, ``f_min``, ``f_max``: (N, 1))."""
    wrench = np.column_stack([thrust, torque])
    motors = np.linalg.solve(allocation(arm, yaw_coeff), wrench[:, :, None])[:, :, 0]
    return saturate(motors, f_min, f_max, airmode)


def _airmode(minus: np.ndarray, plus: np.ndarray, y: np.ndarray, collective: np.ndarray,
             lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Airmode's shares: collective shifted first, then yaw shrunk, then roll/pitch scaled."""
    span_range = hi - lo
    # roll and pitch alone too much: scale them down together to the range
    # (their spread is 2 (|r| + |p|) = 2 max(|r - p|, |r + p|))
    dm, dp = np.abs(minus), np.abs(plus)
    scale = np.minimum(1.0, span_range / np.maximum(2.0 * np.maximum(dm, dp), 1e-300))
    minus, plus, dm, dp = minus * scale, plus * scale, dm * scale, dp * scale
    # yaw: the largest share of it that keeps the spread (|r-p| + |r+p| + 2 |y|) in range
    room = np.maximum(span_range - dm - dp, 0.0)
    y = y * np.minimum(room / np.maximum(2.0 * np.abs(y), 1e-300), 1.0)
    # the collective gives way first: shift it so every motor fits
    top = np.maximum(dm + y, dp - y)
    bottom = np.minimum(y - dm, -y - dp)
    collective = np.minimum(np.maximum(collective, lo - bottom), hi - top)
    return minus, plus, y, collective
