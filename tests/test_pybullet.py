"""PyBullet backend specifics the shared contract tests do not see."""

import numpy as np
import pytest

import icarus
from icarus.backends.pybullet import PybulletPhysics
from icarus.state import DroneState, euler_to_quat


def _env(num_envs: int = 2, **overrides):
    env = icarus.make_env("pybullet", "straight-3", num_envs=num_envs, seed=0, **overrides)
    assert isinstance(env.physics, PybulletPhysics)
    return env


def _state(num: int) -> DroneState:
    state = DroneState.zeros(num)
    state.position[:, 2] = 50.0
    return state


def test_bodies_carry_the_preset_mass_and_inertia() -> None:
    env = _env(drone="crazyflie")
    info = env.physics._client.getDynamicsInfo(env.physics._bodies[1], -1)
    assert info[0] == pytest.approx(env.drone.mass)
    np.testing.assert_allclose(info[2], env.drone.inertia)
    assert env.physics._client.getNumBodies() == 2
    env.close()


def test_reset_round_trips_frames_and_quaternion_order() -> None:
    env = _env(num_envs=3)
    state = _state(3)
    state.quaternion[:] = euler_to_quat(np.array([[0.3, -0.2, 1.0], [0, 0, 0], [-1, 0.5, 3]]))
    state.angular_velocity[:] = [[1.0, 2.0, 3.0], [0, 0, 0], [-4, 0.5, 2]]
    state.velocity[:] = [[1.0, -2.0, 0.5], [0, 0, 0], [3, 0, -1]]
    env.physics_reset(np.arange(3), state)
    got = env.physics_state()
    for field in ("position", "quaternion", "velocity", "angular_velocity"):
        np.testing.assert_allclose(getattr(got, field), getattr(state, field), atol=1e-12)
    env.close()


def test_spin_is_not_clamped_at_100_rad_s() -> None:
    """Bullet caps multibody velocities at 100 by default; the backend lifts the cap."""
    env = _env(num_envs=1)
    state = _state(1)
    state.angular_velocity[:] = [[150.0, 0.0, 0.0]]
    env.physics_reset(np.array([0]), state)
    env.physics_step(np.array([[0.0, 150.0, 0.0, 0.0]]))
    assert env.physics_state().angular_velocity[0, 0] == pytest.approx(150.0)
    env.close()


def test_drones_pass_through_each_other() -> None:
    env = _env(num_envs=2)
    env.physics_reset(np.arange(2), _state(2))  # both at the same point
    command = np.array([[9.81, 1.0, 0.0, 0.0], [9.81, 1.0, 0.0, 0.0]])
    for _ in range(20):
        env.physics_step(command)
    state = env.physics_state()
    np.testing.assert_array_equal(state.position[0], state.position[1])
    assert state.angular_velocity[0, 0] > 0.9  # it did move
    env.close()


def test_each_instance_has_its_own_client() -> None:
    a, b = _env(num_envs=1), _env(num_envs=1)
    assert a.physics._client._client != b.physics._client._client
    for env in (a, b):
        env.physics_reset(np.array([0]), _state(1))
    a.physics_step(np.array([[0.0, 0.0, 0.0, 0.0]]))  # a falls, b does not move
    assert a.physics_state().position[0, 2] < 50.0
    assert b.physics_state().position[0, 2] == 50.0
    a.close()
    b.physics_step(np.array([[9.81, 0.0, 0.0, 0.0]]))  # b survives a's disconnect
    assert b.physics_state().position[0, 2] == pytest.approx(50.0)
    b.close()
    b.close()  # closing twice is harmless
