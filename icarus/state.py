"""Batched drone state and the frame/quaternion helpers every module shares.

Conventions (see docs/conventions.md):

- world frame: x, y horizontal, z up, gravity along -z;
- body frame FLU: x forward, y left, z up, thrust along +z body;
- quaternions scalar-first ``(w, x, y, z)``, rotating body vectors into the world;
- Euler angles roll, pitch, yaw, intrinsic Z-Y-X (yaw first).

All helpers take arrays with the env index first and never loop over envs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # m/s^2, magnitude; gravity points along -z in the world


@dataclass
class DroneState:
    """State of ``N`` drones, float64, world frame unless noted."""

    position: np.ndarray  # (N, 3) m
    quaternion: np.ndarray  # (N, 4) (w, x, y, z), body -> world
    velocity: np.ndarray  # (N, 3) m/s, world frame
    angular_velocity: np.ndarray  # (N, 3) rad/s, body frame
    #: (N, 3) m/s^2, body frame: what an accelerometer read over the last control period
    #: (mean non-gravitational acceleration). Engine backends fill it from the drone model; a
    #: simulator that reports its own IMU passes it here. None: the env estimates it.
    specific_force: np.ndarray | None = None

    @classmethod
    def zeros(cls, num: int) -> DroneState:
        quat = np.zeros((num, 4))
        quat[:, 0] = 1.0
        return cls(np.zeros((num, 3)), quat, np.zeros((num, 3)), np.zeros((num, 3)))

    @property
    def num(self) -> int:
        return self.position.shape[0]

    def copy(self) -> DroneState:
        return DroneState(
            self.position.copy(),
            self.quaternion.copy(),
            self.velocity.copy(),
            self.angular_velocity.copy(),
            None if self.specific_force is None else self.specific_force.copy(),
        )

    def subset(self, idx: np.ndarray) -> DroneState:
        """The states of the envs ``idx`` (a copy)."""
        return DroneState(
            self.position[idx],
            self.quaternion[idx],
            self.velocity[idx],
            self.angular_velocity[idx],
            None if self.specific_force is None else self.specific_force[idx],
        )

    def is_finite(self) -> np.ndarray:
        """(N,) True where every field of the env is finite."""
        return (
            np.isfinite(self.position).all(axis=1)
            & np.isfinite(self.quaternion).all(axis=1)
            & np.isfinite(self.velocity).all(axis=1)
            & np.isfinite(self.angular_velocity).all(axis=1)
        )


def _rotmat_map() -> tuple[np.ndarray, np.ndarray]:
    """Constant (16, 9) map and offset: R.flat = offset + (2 q_i q_j).flat @ map."""
    w, x, y, z = range(4)
    terms = {  # entry of R -> [(sign, i, j)] over products 2 q_i q_j
        0: [(-1, y, y), (-1, z, z)], 1: [(1, x, y), (-1, w, z)], 2: [(1, x, z), (1, w, y)],
        3: [(1, x, y), (1, w, z)], 4: [(-1, x, x), (-1, z, z)], 5: [(1, y, z), (-1, w, x)],
        6: [(1, x, z), (-1, w, y)], 7: [(1, y, z), (1, w, x)], 8: [(-1, x, x), (-1, y, y)],
    }
    linear = np.zeros((16, 9))
    for entry, products in terms.items():
        for sign, i, j in products:
            linear[4 * i + j, entry] += sign
    offset = np.array([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])
    return linear, offset


_ROTMAT_LINEAR, _ROTMAT_OFFSET = _rotmat_map()


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """(N, 4) scalar-first unit quaternions -> (N, 3, 3) body-to-world rotations.

    Every entry of R is 1 or 0 plus a signed sum of products 2 q_i q_j, so the
    whole batch is one outer product and one small matrix product (a few numpy
    calls whatever N is: this runs at every physics substep).
    """
    products = (q[:, :, None] * (2.0 * q)[:, None, :]).reshape(-1, 16)
    return (products @ _ROTMAT_LINEAR + _ROTMAT_OFFSET).reshape(-1, 3, 3)


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(N, 4) scalar-first quaternions -> (N, 3) roll, pitch, yaw (intrinsic Z-Y-X)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=1)


def euler_to_quat(rpy: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw -> (N, 4) scalar-first quaternions."""
    hr, hp, hy = rpy[:, 0] / 2, rpy[:, 1] / 2, rpy[:, 2] / 2
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )


def world_to_body(rotmat: np.ndarray, vec_world: np.ndarray) -> np.ndarray:
    """Express (N, 3) or (N, K, 3) world vectors in the body frames of (N, 3, 3) rotations."""
    if vec_world.ndim == 2:
        return np.einsum("nji,nj->ni", rotmat, vec_world)
    return np.einsum("nji,nkj->nki", rotmat, vec_world)


def body_to_world(rotmat: np.ndarray, vec_body: np.ndarray) -> np.ndarray:
    """Express (N, 3) body vectors in the world frame."""
    return np.einsum("nij,nj->ni", rotmat, vec_body)


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """Scalar-first -> scalar-last (PyBullet's order)."""
    return q[..., [1, 2, 3, 0]]


def quat_xyzw_to_wxyz(q: np.ndarray) -> np.ndarray:
    """Scalar-last (PyBullet's order) -> scalar-first."""
    return q[..., [3, 0, 1, 2]]
