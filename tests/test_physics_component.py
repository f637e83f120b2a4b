"""The physics component: the race core driven by a fake physics object, the spec as the
only thing a backend reads, registration by class, and the older subclass form."""

from __future__ import annotations

import numpy as np
import pytest

import icarus
from icarus import registry
from icarus.env import DroneRacingEnv
from icarus.physics import Physics, PhysicsSpec, is_physics_class
from icarus.state import DroneState


class Rail(Physics):
    """A fake engine: every drone glides along world +x at ``speed``, level, whatever the
    command says (a drone given zero thrust falls instead)."""

    backend_name = "rail"
    speed = 10.0  # m/s

    def __init__(self, spec: PhysicsSpec) -> None:
        super().__init__(spec)
        self._state = DroneState.zeros(spec.num_envs)
        self.resets: list[np.ndarray] = []
        self.commands: list[np.ndarray] = []

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        self.resets.append(np.array(env_ids))
        for field in ("position", "quaternion", "velocity", "angular_velocity"):
            getattr(self._state, field)[env_ids] = getattr(state, field)
        self._state.velocity[env_ids] = [self.speed, 0.0, 0.0]

    def step(self, command: np.ndarray) -> None:
        self.commands.append(command.copy())
        falling = command[:, 0] <= 0.0
        self._state.velocity[falling] = [0.0, 0.0, -self.speed]
        self._state.position += self._state.velocity * self.spec.control_dt

    def state(self) -> DroneState:
        s = self._state
        return DroneState(s.position.copy(), s.quaternion.copy(), s.velocity.copy(),
                          s.angular_velocity.copy())


def _rail_env(**overrides) -> DroneRacingEnv:
    return DroneRacingEnv(track="straight-3", num_envs=2, seed=0, physics=Rail,
                          start_position_noise=0.0, start_yaw_noise=0.0, **overrides)


def test_a_fake_physics_object_drives_the_race_core():
    env = _rail_env()
    env.reset()
    hold = np.array([[0.5, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]])  # env 1: zero thrust
    done_info = None
    for _ in range(int(2.0 * env.config.control_hz)):
        _, _, terminated, _, info = env.step(hold)
        if terminated[0]:
            done_info = info
            break
    assert done_info is not None, "the rail never finished straight-3"
    assert done_info["success"][0] and done_info["gates_passed"][0] == 3
    # 15 m of gates at 10 m/s from x = 0: the lap ends on the step after x = 15
    assert done_info["lap_time"][0] == pytest.approx(1.5, abs=env.control_dt + 1e-9)
    assert env.physics.resets[0].tolist() == [0, 1]  # the first reset: every env


def test_the_race_core_ends_a_falling_drone_at_the_ground():
    env = _rail_env()
    env.reset()
    causes = set()
    for _ in range(50):
        _, _, terminated, _, info = env.step(np.array([[-1.0, 0, 0, 0]] * 2))
        causes |= set(info["crash_cause"][terminated])
        if terminated.all():
            break
    assert causes == {"ground"}


def test_the_physics_gets_the_ctbr_command_and_the_spec_timing():
    env = _rail_env(physics_hz=240, control_hz=30)
    spec = env.physics.spec
    assert (spec.num_envs, spec.substeps, spec.control_dt) == (2, 8, pytest.approx(1 / 30))
    env.reset()
    env.step(np.array([[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, -1.0]]))
    command = env.physics.commands[-1]
    drone = spec.drone
    assert command[0, 0] == pytest.approx(drone.max_collective_accel)  # full thrust, m/s^2
    assert command[0, 1] == pytest.approx(drone.max_body_rate[0])  # full roll rate, rad/s
    assert command[1, 3] == pytest.approx(-drone.max_body_rate[2])


def test_randomized_figures_reach_the_spec_before_reset():
    env = _rail_env(randomize={"mass": [0.8, 1.2]})
    batch = env.physics.spec.drone_batch
    assert env.physics.spec.randomized
    env.reset()
    assert not np.allclose(batch.mass[:, 0], env.drone.mass)  # the episode's draws, per env


def test_a_physics_class_registers_and_builds_by_name(monkeypatch):
    monkeypatch.setitem(registry._extra_backends, "rail", Rail)
    env = icarus.make_env("rail", "straight-3", num_envs=3)
    assert isinstance(env.physics, Rail) and env.backend_name == "rail"
    assert is_physics_class(Rail) and not is_physics_class(object)
    monkeypatch.setitem(registry._extra_backends, "junk", dict)
    with pytest.raises(icarus.errors.IcarusUserError, match="neither a physics component"):
        registry.get_backend("junk")


def test_an_env_without_physics_says_how_to_get_one():
    with pytest.raises(TypeError, match="physics=<a Physics class>"):
        DroneRacingEnv(track="straight-3")


class OldFormRail(DroneRacingEnv):
    """The older form: a subclass overriding the four hooks (still supported)."""

    backend_name = "old-rail"

    def physics_init(self) -> None:
        self.rail = Rail(self.physics_spec())

    def physics_reset(self, env_ids, state) -> None:
        self.rail.reset(env_ids, state)

    def physics_step(self, command) -> None:
        self.rail.step(command)

    def physics_state(self) -> DroneState:
        return self.rail.state()


def test_the_older_subclass_form_still_flies():
    new, old = _rail_env(), OldFormRail(track="straight-3", num_envs=2, seed=0,
                                        start_position_noise=0.0, start_yaw_noise=0.0)
    a, _ = new.reset()
    b, _ = old.reset()
    np.testing.assert_array_equal(a, b)
    for _ in range(10):
        step_new = new.step(np.zeros((2, 4)) + 0.5)
        step_old = old.step(np.zeros((2, 4)) + 0.5)
        np.testing.assert_array_equal(step_new[0], step_old[0])
