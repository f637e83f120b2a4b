"""An out-of-tree ICARUS backend for a simulator that takes CTBR commands itself.

``ToySimulator`` stands in for a competition simulator: it has its own API,
its own conventions (scalar-last quaternions, like ROS), accepts a
collective-thrust + body-rates command and closes the rate loop internally
(a first-order response with the drone's rate-loop time constant). Its
rigid-body model is exact for constant thrust and rates over a step.

``ToyPhysics`` is the adapter: a physics component (``icarus.physics.Physics``) whose
``reset``, ``step`` and ``state`` are each a few lines that translate between ICARUS's
contract and the simulator's API; it reads nothing but its ``PhysicsSpec``.
Because the simulator closes the rate loop, the adapter passes the command
through and does not use the drone model of ``icarus.dynamics``.
"""

from __future__ import annotations

import numpy as np

from icarus.physics import Physics, PhysicsSpec
from icarus.state import DroneState, quat_wxyz_to_xyzw, quat_xyzw_to_wxyz

__all__ = ["ToyPhysics", "ToySimulator"]


def _quat_mul_xyzw(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of (N, 4) scalar-last quaternions."""
    pv, pw = p[:, :3], p[:, 3:]
    qv, qw = q[:, :3], q[:, 3:]
    v = pw * qv + qw * pv + np.cross(pv, qv)
    w = pw * qw - np.sum(pv * qv, axis=1, keepdims=True)
    return np.concatenate([v, w], axis=1)


def _rotate_z_xyzw(q: np.ndarray) -> np.ndarray:
    """The body z axis in the world for (N, 4) scalar-last quaternions."""
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)


class ToySimulator:
    """The "competition simulator": N drones, CTBR in, state out, fixed step ``dt``."""

    def __init__(self, num_drones: int, dt: float, rate_time_constant: np.ndarray,
                 gravity: float = 9.81):
        self.dt = dt
        self.gravity = gravity
        self.decay = np.exp(-dt / np.asarray(rate_time_constant, dtype=np.float64))
        self.position = np.zeros((num_drones, 3))
        self.orientation_xyzw = np.tile([0.0, 0.0, 0.0, 1.0], (num_drones, 1))
        self.velocity = np.zeros((num_drones, 3))
        self.body_rates = np.zeros((num_drones, 3))

    def set_state(self, ids, position, orientation_xyzw, velocity, body_rates) -> None:
        self.position[ids] = position
        self.orientation_xyzw[ids] = orientation_xyzw
        self.velocity[ids] = velocity
        self.body_rates[ids] = body_rates

    def step(self, thrust: np.ndarray, rates: np.ndarray) -> None:
        """One step: mass-normalized thrust (N,) m/s^2, body-rate setpoints (N, 3) rad/s."""
        # Internal rate loop: first-order response, and the mean rate over the step.
        old = self.body_rates
        new = rates + (old - rates) * self.decay
        lag = (1.0 - self.decay) / (-np.log(self.decay))  # mean of exp over the step
        mean_rate = rates + (old - rates) * lag
        self.body_rates = new
        # Attitude: rotate by the mean rate (body frame, so multiply on the right).
        angle = mean_rate * self.dt
        half = 0.5 * np.linalg.norm(angle, axis=1, keepdims=True)
        axis = angle / np.maximum(2.0 * half, 1e-12)
        dq = np.concatenate([axis * np.sin(half), np.cos(half)], axis=1)
        q_old = self.orientation_xyzw
        q_new = _quat_mul_xyzw(q_old, dq)
        q_new /= np.linalg.norm(q_new, axis=1, keepdims=True)
        self.orientation_xyzw = q_new
        # Translation: thrust along the mean body z, gravity along -z, trapezoidal.
        z_axis = 0.5 * (_rotate_z_xyzw(q_old) + _rotate_z_xyzw(q_new))
        accel = thrust[:, None] * z_axis
        accel[:, 2] -= self.gravity
        self.position += self.velocity * self.dt + 0.5 * accel * self.dt**2
        self.velocity += accel * self.dt


class ToyPhysics(Physics):
    """``ToySimulator`` as ICARUS physics: the adapter a competition backend needs."""

    backend_name = "toy"

    def __init__(self, spec: PhysicsSpec) -> None:
        super().__init__(spec)
        self.sim = ToySimulator(spec.num_envs, spec.physics_dt,
                                1.0 / np.asarray(spec.drone.rate_gain))

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        self.sim.set_state(env_ids, state.position, quat_wxyz_to_xyzw(state.quaternion),
                           state.velocity, state.angular_velocity)

    def step(self, command: np.ndarray) -> None:
        for _ in range(self.spec.substeps):  # the simulator's step is physics_dt
            self.sim.step(command[:, 0], command[:, 1:])

    def state(self) -> DroneState:
        return DroneState(
            position=self.sim.position.copy(),
            quaternion=quat_xyzw_to_wxyz(self.sim.orientation_xyzw),
            velocity=self.sim.velocity.copy(),
            angular_velocity=self.sim.body_rates.copy(),
        )
