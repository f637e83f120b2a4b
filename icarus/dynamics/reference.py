"""The reference flight: the ICARUS drone model on a plain numpy rigid body.

``simulate`` flies a CTBR command sequence with ``DroneDynamics`` (the very
model the engine backends run) on a semi-implicit Euler rigid body, the
scheme MuJoCo's Euler integrator and PyBullet use:

    v += dt (F / m + g);  w += dt J^-1 (tau - w x J w);  p += dt v;  q = q * exp(dt w / 2)

with ``F`` and ``tau`` from the state at the start of the step. It is what
``icarus check-backend`` expects of a backend that claims to fly a drone
file: the same numbers give the same flight, whatever the engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..drone import DroneParams
from ..state import GRAVITY, DroneState, quat_to_rotmat
from .model import DroneDynamics
from .rate import gyroscopic_torque


@dataclass
class ReferenceFlight:
    states: DroneState  # T+1 rows per drone: (T+1, N, ...) arrays, row 0 the start
    specific_force: np.ndarray  # (T, N, 3) body frame, mean over each control period


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 4) Hamilton products p q of scalar-first quaternions."""
    pw, pv = p[:, :1], p[:, 1:]
    qw, qv = q[:, :1], q[:, 1:]
    w = pw * qw - np.sum(pv * qv, axis=1, keepdims=True)
    v = pw * qv + qw * pv + np.cross(pv, qv)
    return np.concatenate([w, v], axis=1)


def integrate_body_rate(quaternion: np.ndarray, omega_body: np.ndarray, dt: float) -> np.ndarray:
    """Rotate (N, 4) attitudes by a constant body rate for ``dt``, renormalized."""
    angle = np.linalg.norm(omega_body, axis=1, keepdims=True) * dt
    axis = omega_body / np.maximum(np.linalg.norm(omega_body, axis=1, keepdims=True), 1e-300)
    delta = np.concatenate([np.cos(angle / 2), axis * np.sin(angle / 2)], axis=1)
    q = quat_multiply(quaternion, delta)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def simulate(drone: DroneParams, commands: np.ndarray, start: DroneState,
             physics_hz: int = 500, control_hz: int = 50) -> ReferenceFlight:
    """Fly (T, N, 4) (or (T, 4) for one drone) CTBR ``commands`` from ``start``."""
    commands = np.asarray(commands, dtype=np.float64)
    if commands.ndim == 2:
        commands = commands[:, None, :]
    steps, num = commands.shape[0], start.num
    dt = 1.0 / physics_hz
    substeps = physics_hz // control_hz
    dynamics = DroneDynamics(drone, num, dt)
    dynamics.reset(np.arange(num), start.angular_velocity)
    p, q, v, w = (np.array(getattr(start, f), dtype=np.float64)
                  for f in ("position", "quaternion", "velocity", "angular_velocity"))
    inertia = np.tile(np.asarray(drone.inertia, dtype=np.float64), (num, 1))
    gravity = np.array([0.0, 0.0, -GRAVITY])
    rows = [DroneState(p.copy(), q.copy(), v.copy(), w.copy())]
    specific = np.empty((steps, num, 3))
    for k in range(steps):
        dynamics.begin_period()
        for _ in range(substeps):
            rotmat = quat_to_rotmat(q)
            force, torque_world = dynamics.step(commands[k], rotmat, v, w)
            torque_body = np.einsum("nji,nj->ni", rotmat, torque_world)
            v = v + dt * (force / drone.mass + gravity)
            w = w + dt * (torque_body - gyroscopic_torque(w, inertia)) / inertia
            p = p + dt * v
            q = integrate_body_rate(q, w, dt)
        specific[k] = dynamics.mean_specific_force()
        rows.append(DroneState(p.copy(), q.copy(), v.copy(), w.copy()))
    states = DroneState(*(np.stack([getattr(r, f) for r in rows])
                          for f in ("position", "quaternion", "velocity", "angular_velocity")))
    return ReferenceFlight(states, specific)
