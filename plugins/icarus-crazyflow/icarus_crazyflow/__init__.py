"""crazyflow as an ICARUS backend: a real third-party simulator that takes body rates.

crazyflow (PyPI; JAX + MuJoCo) simulates Crazyflies with the firmware's
Mellinger controller and a first-principles model (rotor dynamics, drag).
It is a CTBR-in simulator for ICARUS: the adapter hands it the command (body
rates and collective thrust) and reads the state back; ICARUS's drone model
is not used. What crazyflow does differently from ICARUS's ideal drone
(rotor lag, idle thrust, drag, the firmware's rate loop) is described by a
drone file fitted with ``icarus sysid --backend crazyflow``.

What the adapter takes care of:

- the ``body_rate`` mode of the Mellinger controller also levels the drone at
  its current yaw (the firmware has no pure rate mode); its attitude gains
  ``kR`` and ``ki_m`` are zeroed so it tracks body rates only;
- the rotors start at 0 RPM: a reset sets them to the hover speed;
- the pipeline clamps the drone at the floor: that stage is removed (ground
  contact is race logic in ICARUS);
- its state is float32 with scalar-last quaternions: converted to float64,
  scalar-first;
- thrust is in newtons of the simulated airframe: the mass-normalized command
  is multiplied by crazyflow's own mass (not the ICARUS drone label's);
- JAX runs on the CPU; MuJoCo's log file (MUJOCO_LOG.TXT) and warnings stay
  out of the working directory.

Options (``[env] backend_options``): ``drone``, the crazyflow airframe
(default ``cf21B_500``). The accelerometer is the
mean specific force over the control period, from crazyflow's velocity
change and attitude at each physics step.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from icarus.physics import Physics, PhysicsSpec
from icarus.state import GRAVITY, DroneState, quat_to_rotmat

__all__ = ["CrazyflowPhysics"]


class CrazyflowOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    drone: str = Field("cf21B_500", description="crazyflow airframe (crazyflow.Drone).")


@contextlib.contextmanager
def _quiet_in_tmp():
    """Run with stdout/stderr silenced (MuJoCo's C code prints warnings there) and the cwd in
    a temporary folder (MuJoCo appends to MUJOCO_LOG.TXT in the cwd)."""
    cwd = os.getcwd()
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    with tempfile.TemporaryDirectory(prefix="icarus-crazyflow-") as tmp:
        os.chdir(tmp)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(
                    io.StringIO()):
                yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in (*saved, devnull):
                os.close(fd)
            os.chdir(cwd)


DRONE_FILE = Path(__file__).with_name("cf21B_500.toml")


class CrazyflowPhysics(Physics):
    """crazyflow as ICARUS physics: one crazyflow world per ICARUS env, one drone each."""

    backend_name = "crazyflow"
    options_model: ClassVar[type[BaseModel]] = CrazyflowOptions
    #: The drone file that describes crazyflow's cf21B_500 (fitted with ``icarus sysid``).
    default_drone: ClassVar[str | None] = str(DRONE_FILE)
    def __init__(self, spec: PhysicsSpec) -> None:
        super().__init__(spec)
        self.num_envs, physics_hz = spec.num_envs, spec.physics_hz
        os.environ.setdefault("JAX_PLATFORMS", "cpu")
        with _quiet_in_tmp():
            # crazyflow first: it sets SCIPY_ARRAY_API before anything imports scipy
            from crazyflow import Sim  # isort: skip
            import jax.numpy as jnp
            from crazyflow.control.transform import motor_force2rotor_vel
            from crazyflow.utils import leaf_replace

            rate_hz = 500 if physics_hz % 500 == 0 else physics_hz
            self.sim = Sim(n_worlds=self.num_envs, n_drones=1, control="body_rate",
                           drone=spec.options.drone, freq=physics_hz,
                           body_rate_freq=rate_hz, force_torque_freq=rate_hz,
                           state_freq=min(100, rate_hz), attitude_freq=rate_hz,
                           rng_key=spec.seed)
            controls = self.sim.data.controls
            params = dict(controls.body_rate.params)
            params["kR"] = jnp.zeros_like(jnp.asarray(params["kR"]))
            params["ki_m"] = jnp.zeros_like(jnp.asarray(params["ki_m"]))
            body_rate = controls.body_rate.replace(params=params)
            self.sim.data = self.sim.data.replace(controls=controls.replace(body_rate=body_rate))
            self.sim.default_data = self.sim.default_data.replace(
                controls=self.sim.default_data.controls.replace(body_rate=body_rate))
            del self.sim.step_pipeline["clip_floor_pos"]
            self.sim._step = self.sim.build_step_fn()
        self._jnp, self._leaf_replace = jnp, leaf_replace
        self.sim_mass = float(np.asarray(self.sim.data.params.mass).reshape(-1)[0])
        hover = motor_force2rotor_vel(jnp.full((4,), self.sim_mass * GRAVITY / 4.0),
                                      self.sim.data.params.rpm2thrust)
        self._hover_rpm = np.asarray(hover, dtype=np.float64).reshape(-1)[-4:]
        self._specific_force = np.tile([0.0, 0.0, GRAVITY], (self.num_envs, 1))

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        jnp, n = self._jnp, self.num_envs
        env_ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        self._specific_force[env_ids] = np.einsum(
            "nji,j->ni", quat_to_rotmat(state.quaternion), np.array([0.0, 0.0, GRAVITY]))
        mask = np.zeros(n, dtype=bool)
        mask[env_ids] = True
        self.sim.reset(jnp.asarray(mask))

        def full(values: np.ndarray, width: int) -> np.ndarray:
            out = np.zeros((n, 1, width), dtype=np.float32)
            out[env_ids, 0] = values
            return jnp.asarray(out)

        quat_xyzw = state.quaternion[:, [1, 2, 3, 0]]
        states = self._leaf_replace(
            self.sim.data.states, jnp.asarray(mask),
            pos=full(state.position, 3), quat=full(quat_xyzw, 4), vel=full(state.velocity, 3),
            ang_vel=full(state.angular_velocity, 3),
            rotor_vel=full(np.tile(self._hover_rpm, (env_ids.size, 1)), 4))
        self.sim.data = self.sim.data.replace(states=states)

    def step(self, command: np.ndarray) -> None:
        cmd = np.empty((self.num_envs, 1, 4), dtype=np.float32)
        cmd[:, 0, :3] = command[:, 1:]
        cmd[:, 0, 3] = command[:, 0] * self.sim_mass
        self.sim.body_rate_control(self._jnp.asarray(cmd))
        # One physics step at a time, so that the accelerometer is the mean specific force
        # over the period, R^T (dv/dt + g) per step (crazyflow reports no IMU here)
        total = np.zeros((self.num_envs, 3))
        s = self.sim.data.states
        velocity, quat = np.asarray(s.vel, np.float64)[:, 0], np.asarray(s.quat, np.float64)[:, 0]
        for _ in range(self.spec.substeps):
            self.sim.step(1)
            s = self.sim.data.states
            new_velocity = np.asarray(s.vel, np.float64)[:, 0]
            accel = (new_velocity - velocity) * self.spec.physics_hz
            accel[:, 2] += GRAVITY
            total += np.einsum("nji,nj->ni", quat_to_rotmat(quat[:, [3, 0, 1, 2]]), accel)
            velocity, quat = new_velocity, np.asarray(s.quat, np.float64)[:, 0]
        self._specific_force = total / self.spec.substeps

    def state(self) -> DroneState:
        s = self.sim.data.states
        quat = np.asarray(s.quat, dtype=np.float64)[:, 0][:, [3, 0, 1, 2]]
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        return DroneState(
            position=np.asarray(s.pos, dtype=np.float64)[:, 0].copy(),
            quaternion=quat,
            velocity=np.asarray(s.vel, dtype=np.float64)[:, 0].copy(),
            angular_velocity=np.asarray(s.ang_vel, dtype=np.float64)[:, 0].copy(),
            specific_force=self._specific_force.copy(),
        )
