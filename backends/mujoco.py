"""MuJoCo backend: one model holding every drone, one ``mj_step`` per substep.

The MJCF is generated in code from ``DroneParams``: one free body per drone
with the preset's mass and principal inertia, contacts disabled (drones pass
through each other; ground and gate collisions are race logic in the core),
no air, and no automatic reset on NaN (MuJoCo's default resets the whole model, which
would teleport every drone when one blows up; the core ends that one env's episode
instead). At each physics substep the shared drone model
(``icarus.dynamics.DroneDynamics``: latency, rate loop, mixer, motors, drag)
turns the CTBR command into a world force and torque per drone, applied to all
drones at once through ``xfrc_applied``; the mean specific force it reports
over the control period is the IMU reading. State is read from array views of ``qpos``/``qvel`` and
returned as copies: MuJoCo's free-joint angular velocity is already in the
body frame and its quaternion is scalar-first, as ``DroneState`` wants.
"""

from __future__ import annotations

import mujoco
import numpy as np

from icarus.drone import DroneParams
from icarus.env import DroneRacingEnv
from icarus.physics import Physics, PhysicsSpec
from icarus.state import GRAVITY, DroneState, quat_to_rotmat


def drone_mjcf(
    params: DroneParams, num_drones: int, timestep: float, integrator: str = "Euler"
) -> str:
    """MJCF text for ``num_drones`` copies of ``params``."""
    ixx, iyy, izz = params.inertia
    arm = params.arm_length / np.sqrt(2.0)
    rotor = 0.4 * params.arm_length
    body = params.arm_length * 0.35
    bodies = []
    for i in range(num_drones):
        rotors = "".join(
            f'<geom type="cylinder" size="{rotor:.4f} 0.005" pos="{sx * arm:.4f} {sy * arm:.4f} '
            f'0.01" rgba=".2 .2 .2 .6"/>'
            for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))
        )
        bodies.append(
            f'<body name="drone{i}" pos="0 0 1"><freejoint/>'
            f'<inertial pos="0 0 0" mass="{params.mass}" diaginertia="{ixx} {iyy} {izz}"/>'
            f'<geom type="box" size="{body:.4f} {body / 2:.4f} {body / 5:.4f}" rgba=".8 .2 .1 1"/>'
            f'<geom type="box" size="{arm:.4f} 0.005 0.004" euler="0 0 45"/>'
            f'<geom type="box" size="{arm:.4f} 0.005 0.004" euler="0 0 -45"/>'
            f"{rotors}</body>"
        )
    return (
        '<mujoco model="icarus">'
        f'<option timestep="{timestep}" integrator="{integrator}" gravity="0 0 {-GRAVITY}" '
        'density="0" viscosity="0"><flag contact="disable" autoreset="disable"/></option>'
        '<default><geom contype="0" conaffinity="0" mass="0"/></default>'
        f"<worldbody>{''.join(bodies)}</worldbody></mujoco>"
    )


class MujocoPhysics(Physics):
    """All ``num_envs`` drones in one MuJoCo model."""

    backend_name = "mujoco"
    #: MuJoCo's semi-implicit Euler: 3.3x the speed of RK4 for free bodies here, and at
    #: 2-4 ms steps its error is far below the parity tolerance (docs/results.md).
    integrator = "Euler"

    def __init__(self, spec: PhysicsSpec):
        super().__init__(spec)
        n = spec.num_envs
        self.model = mujoco.MjModel.from_xml_string(
            drone_mjcf(spec.drone, n, spec.physics_dt, self.integrator)
        )
        self.data = mujoco.MjData(self.model)
        if self.model.nq != 7 * n or self.model.nv != 6 * n:
            raise RuntimeError("generated model does not have one free joint per drone")
        self._qpos = self.data.qpos.reshape(n, 7)  # views into MuJoCo's buffers
        self._qvel = self.data.qvel.reshape(n, 6)
        self._xfrc = self.data.xfrc_applied[1:]  # body 0 is the world
        self._dof_m0 = self.model.dof_M0.reshape(n, 6)  # a view: mass, mass, mass, Ixx, Iyy, Izz
        self.dynamics = spec.drone_dynamics()

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        self._qpos[env_ids, 0:3] = state.position
        self._qpos[env_ids, 3:7] = state.quaternion
        self._qvel[env_ids, 0:3] = state.velocity
        self._qvel[env_ids, 3:6] = state.angular_velocity
        self.data.qacc_warmstart[:] = 0.0
        randomized = self.spec.randomized
        if randomized:  # this episode's drones: bodies and drone model
            batch = self.spec.drone_batch
            self.model.body_mass[env_ids + 1] = batch.mass[env_ids, 0]
            self.model.body_inertia[env_ids + 1] = batch.inertia[env_ids]
            # MuJoCo keeps the (constant) mass matrix of a "simple" free body in dof_M0,
            # computed when the model is compiled: set it too (mj_setConst would, at ~10 ms
            # for 256 drones per reset)
            self._dof_m0[env_ids, 0:3] = batch.mass[env_ids]
            self._dof_m0[env_ids, 3:6] = batch.inertia[env_ids]
        self.dynamics.reset(env_ids, state.angular_velocity, refresh=randomized)

    def step(self, command: np.ndarray) -> None:
        qpos, qvel, xfrc = self._qpos, self._qvel, self._xfrc
        dynamics = self.dynamics
        dynamics.begin_period()
        for _ in range(self.spec.substeps):
            rotmat = quat_to_rotmat(qpos[:, 3:7])
            xfrc[:, 0:3], xfrc[:, 3:6] = dynamics.step(command, rotmat, qvel[:, 0:3],
                                                       qvel[:, 3:6])
            # A NaN force on one body makes MuJoCo's force accumulation NaN for every body;
            # a drone whose state blew up gets no force (the core ends its episode).
            np.nan_to_num(xfrc, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            mujoco.mj_step(self.model, self.data)

    def state(self) -> DroneState:
        return DroneState(
            position=self._qpos[:, 0:3].copy(),
            quaternion=self._qpos[:, 3:7].copy(),
            velocity=self._qvel[:, 0:3].copy(),
            angular_velocity=self._qvel[:, 3:6].copy(),
            specific_force=self.dynamics.mean_specific_force(),
        )


class MujocoRaceEnv(DroneRacingEnv):
    """``DroneRacingEnv`` flying ``MujocoPhysics`` (what ``make_env(backend="mujoco")``
    builds), for code that names the env class."""

    physics_class = MujocoPhysics
