"""PyBullet backend: one ``DIRECT`` client per env instance, every drone in it.

Each drone is a single-link multibody built in code from ``DroneParams``:
the preset's mass, its principal inertia set explicitly (PyBullet would
otherwise derive one from the collision shape), the inertial frame at the
body origin (so the base position is the centre of mass), no linear or
angular damping, sleeping disabled, and collisions off (collision filter
group and mask 0): drones pass through each other, and ground and gate
crashes are race logic in the core. There is no ground plane.

At each physics substep the backend reads every drone's pose and velocity,
runs the shared drone model (``icarus.dynamics.DroneDynamics``) once for all
drones, then applies one world-frame force (thrust plus drag, at the centre of
mass) and one world-frame torque per drone and calls ``stepSimulation``. PyBullet clears
external forces after every ``stepSimulation``, so they are applied again at
every substep. Conventions handled here:

- PyBullet quaternions are scalar-last ``(x, y, z, w)``; ``DroneState`` is
  scalar-first: converted with ``icarus.state`` helpers;
- ``getBaseVelocity`` reports the angular velocity in the WORLD frame;
  ``DroneState`` and the controller want it in the body frame;
- torques are applied with ``WORLD_FRAME`` (rotated here): ``LINK_FRAME`` on
  a multibody base is applied in the wrong frame by some PyBullet versions.

PyBullet integrates with semi-implicit Euler at ``physics_dt``, like the
MuJoCo backend (its Euler integrator); ``icarus.parity`` measures how far
apart they fly (machine precision, docs/results.md).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from collections.abc import Iterator

import numpy as np

from icarus.env import DroneRacingEnv
from icarus.physics import Physics, PhysicsSpec
from icarus.state import (
    GRAVITY,
    DroneState,
    body_to_world,
    quat_to_rotmat,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    world_to_body,
)


@contextlib.contextmanager
def _native_stdout_silenced() -> Iterator[None]:
    """Silence what PyBullet's C code prints on stdout (its build time at import,
    ``argv[0]=`` at connect), which would otherwise land in the middle of
    machine-readable CLI output. A no-op where file descriptors cannot be swapped."""
    try:
        libc = ctypes.CDLL(None)
        sys.stdout.flush()
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
    except (OSError, AttributeError, ValueError):
        yield
        return
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        libc.fflush(None)  # C stdio buffers hold the text until flushed
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


with _native_stdout_silenced():
    import pybullet
    from pybullet_utils import bullet_client


# Bullet clamps every multibody velocity coordinate (the base's 6 included) to
# ``maxJointVelocity``, 100 by default: a tumbling drone (or one reset spinning)
# would be capped at 100 rad/s. Raised so that only the physics limits it.
MAX_ENGINE_VELOCITY = 1.0e4


class PybulletPhysics(Physics):
    """All ``num_envs`` drones in one PyBullet DIRECT client."""

    backend_name = "pybullet"

    def __init__(self, spec: PhysicsSpec):
        super().__init__(spec)
        n, params = spec.num_envs, spec.drone
        with _native_stdout_silenced():
            self._client: bullet_client.BulletClient | None = bullet_client.BulletClient(
                connection_mode=pybullet.DIRECT
            )
        client = self._client
        client.resetSimulation()
        client.setGravity(0.0, 0.0, -GRAVITY)
        client.setTimeStep(spec.physics_dt)
        client.setPhysicsEngineParameter(numSubSteps=0)

        half = params.arm_length * 0.35
        shape = client.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=[half, half / 2.0, half / 5.0]
        )
        self._bodies: list[int] = []
        for i in range(n):
            body = client.createMultiBody(
                baseMass=params.mass,
                baseCollisionShapeIndex=shape,
                baseVisualShapeIndex=-1,
                basePosition=[0.0, 0.0, 1.0 + i],
                baseOrientation=[0.0, 0.0, 0.0, 1.0],
                baseInertialFramePosition=[0.0, 0.0, 0.0],
                baseInertialFrameOrientation=[0.0, 0.0, 0.0, 1.0],
            )
            client.changeDynamics(
                body,
                -1,
                mass=params.mass,
                localInertiaDiagonal=list(params.inertia),
                linearDamping=0.0,
                angularDamping=0.0,
                activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
                # Bullet clamps multibody velocities, the base's included, to 100 rad/s.
                maxJointVelocity=MAX_ENGINE_VELOCITY,
            )
            client.setCollisionFilterGroupMask(body, -1, 0, 0)
            self._bodies.append(body)
        mass, inertia = client.getDynamicsInfo(self._bodies[0], -1)[0:3:2]
        if not (np.isclose(mass, params.mass) and np.allclose(inertia, params.inertia)):
            raise RuntimeError(
                f"PyBullet body has mass {mass} and inertia {inertia}, expected "
                f"{params.mass} and {params.inertia}"
            )

        # Bound once: BulletClient builds a partial on every attribute access.
        self._get_pose = client.getBasePositionAndOrientation
        self._get_velocity = client.getBaseVelocity
        self._apply_force = client.applyExternalForce
        self._apply_torque = client.applyExternalTorque
        self._step_simulation = client.stepSimulation
        self._reset_pose = client.resetBasePositionAndOrientation
        self._reset_velocity = client.resetBaseVelocity

        self.dynamics = spec.drone_dynamics()
        # Engine-side state, refreshed by ``_read`` (world frame, scalar-last quaternion).
        self._pos = np.zeros((n, 3))
        self._quat_xyzw = np.zeros((n, 4))
        self._vel = np.zeros((n, 3))
        self._omega_world = np.zeros((n, 3))
        self._fresh = False

    def _read(self) -> None:
        """Fetch every drone's pose and velocity from the engine (if not already fresh)."""
        if self._fresh:
            return
        get_pose, get_velocity, bodies = self._get_pose, self._get_velocity, self._bodies
        # One list of tuples per quantity, then one array conversion each: several times
        # faster than assigning tuples into array rows drone by drone.
        poses = [get_pose(body) for body in bodies]
        velocities = [get_velocity(body) for body in bodies]
        self._pos[:] = [p for p, _ in poses]
        self._quat_xyzw[:] = [q for _, q in poses]
        self._vel[:] = [v for v, _ in velocities]
        self._omega_world[:] = [w for _, w in velocities]
        self._fresh = True

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        env_ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        quat_wxyz = state.quaternion / np.linalg.norm(state.quaternion, axis=1, keepdims=True)
        quat = quat_wxyz_to_xyzw(quat_wxyz)
        omega_world = body_to_world(quat_to_rotmat(quat_wxyz), state.angular_velocity)
        batch, randomized = self.spec.drone_batch, self.spec.randomized
        for row, i in enumerate(env_ids):
            body = self._bodies[i]
            if randomized:  # this episode's drone
                self._client.changeDynamics(body, -1, mass=float(batch.mass[i, 0]),
                                            localInertiaDiagonal=batch.inertia[i].tolist())
            self._reset_pose(body, state.position[row].tolist(), quat[row].tolist())
            self._reset_velocity(body, state.velocity[row].tolist(), omega_world[row].tolist())
        self.dynamics.reset(env_ids, state.angular_velocity, refresh=randomized)
        self._fresh = False

    def step(self, command: np.ndarray) -> None:
        bodies, world = self._bodies, pybullet.WORLD_FRAME
        apply_force, apply_torque = self._apply_force, self._apply_torque
        dynamics = self.dynamics
        dynamics.begin_period()
        for _ in range(self.spec.substeps):
            self._read()
            rotmat = quat_to_rotmat(quat_xyzw_to_wxyz(self._quat_xyzw))
            omega_body = world_to_body(rotmat, self._omega_world)
            force_world, torque_world = dynamics.step(command, rotmat, self._vel, omega_body)
            force = force_world.tolist()
            torque = torque_world.tolist()
            pos = self._pos.tolist()
            for i, body in enumerate(bodies):
                apply_force(body, -1, force[i], pos[i], world)
                apply_torque(body, -1, torque[i], world)
            self._step_simulation()
            self._fresh = False

    def state(self) -> DroneState:
        self._read()
        quat = quat_xyzw_to_wxyz(self._quat_xyzw)
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        return DroneState(
            position=self._pos.copy(),
            quaternion=quat,
            velocity=self._vel.copy(),
            angular_velocity=world_to_body(quat_to_rotmat(quat), self._omega_world),
            specific_force=self.dynamics.mean_specific_force(),
        )

    def close(self) -> None:
        client = getattr(self, "_client", None)
        if client is not None:
            self._client = None
            try:
                client.disconnect()
            except pybullet.error:
                pass


class PybulletRaceEnv(DroneRacingEnv):
    """``DroneRacingEnv`` flying ``PybulletPhysics`` (what ``make_env(backend="pybullet")``
    builds), for code that names the env class."""

    physics_class = PybulletPhysics
