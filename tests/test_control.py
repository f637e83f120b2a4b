"""Action mapping, rate loop, mixer, clipping and motor lag of the ideal drone: pure numpy."""

import numpy as np
import pytest

from icarus.control import action_to_command, check_actions_finite, command_to_action
from icarus.drone import CRAZYFLIE, PRESETS, RACER, get_preset
from icarus.dynamics import DroneDynamics
from icarus.dynamics.mixer import mix, mixer_matrix, wrench_from_motors
from icarus.errors import IcarusUserError
from icarus.state import GRAVITY


def test_action_mapping_endpoints_and_clipping():
    a = np.array([[-1, -1, -1, -1], [1, 1, 1, 1], [0, 0.5, 0, 0], [5, -7, 0, 0]], float)
    c = action_to_command(a, RACER)
    assert c[0].tolist() == [0.0, -10.0, -10.0, -5.0]
    assert c[1, 0] == pytest.approx(RACER.thrust_to_weight * GRAVITY)
    assert c[1, 1:].tolist() == [10.0, 10.0, 5.0]
    assert c[2, 1] == pytest.approx(5.0)
    np.testing.assert_allclose(c[3], c[1] * [1, -1, 0, 0])  # clipped to the range


def test_command_to_action_inverts_the_mapping():
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (50, 4))
    np.testing.assert_allclose(command_to_action(action_to_command(a, RACER), RACER), a)


@pytest.mark.parametrize("params", [RACER, CRAZYFLIE])
def test_hover_action_balances_gravity(params):
    c = action_to_command(np.array([[params.hover_action, 0, 0, 0]]), params)
    assert c[0, 0] == pytest.approx(GRAVITY)
    ctrl = DroneDynamics(params, 1, 0.002)
    thrust, torque = ctrl.body_wrench(c, np.zeros((1, 3)))
    assert thrust[0] == pytest.approx(params.mass * GRAVITY)
    np.testing.assert_allclose(torque, 0.0, atol=1e-12)
    np.testing.assert_allclose(ctrl.motor_thrust, params.mass * GRAVITY / 4)


def test_mixer_is_invertible_and_signs_are_flu():
    m = mixer_matrix(RACER)
    assert np.linalg.matrix_rank(m) == 4
    roll = m @ np.array([1.0, 1.0, 0.0, 0.0])  # left motors (0, 1) up: roll right-side-down
    assert roll[1] > 0 and roll[2] == pytest.approx(0.0)
    pitch = m @ np.array([0.0, 1.0, 1.0, 0.0])  # rear motors up: nose down = +pitch (FLU)
    assert pitch[2] > 0 and pitch[1] == pytest.approx(0.0)


def test_gyroscopic_term_is_cancelled():
    """With w_des = w the controller outputs exactly w x Jw, so J dw/dt = tau - w x Jw = 0."""
    ctrl = DroneDynamics(RACER, 1, 0.002)
    w = np.array([[2.0, -1.0, 4.0]])
    cmd = np.array([[GRAVITY * 1.5, *w[0]]])
    setpoint = ctrl.motor_setpoints(cmd, w)
    wrench = setpoint @ mixer_matrix(RACER).T
    jw = np.asarray(RACER.inertia) * w
    np.testing.assert_allclose(wrench[0, 1:], np.cross(w, jw)[0], atol=1e-12)


def test_closed_loop_tracks_with_time_constant_one_over_kp():
    """Integrate Euler's equation with the controller: each axis is first order at Kp."""
    dt, steps = 1e-4, 300
    ctrl = DroneDynamics(RACER, 1, dt)
    J = np.asarray(RACER.inertia)
    w = np.array([[0.0, 0.0, 3.0]])  # spinning in yaw couples roll and pitch without the term
    target = np.array([[4.0, -3.0, 3.0]])
    for _ in range(steps):
        _, tau = ctrl.body_wrench(np.array([[GRAVITY, *target[0]]]), w)
        w = w + dt * (tau - np.cross(w, J * w)) / J
    t = steps * dt
    expected = target + (np.array([[0.0, 0.0, 3.0]]) - target) * np.exp(-t * np.array(
        RACER.rate_gain))
    np.testing.assert_allclose(w, expected, atol=0.05)


def test_motor_thrusts_are_clipped():
    ctrl = DroneDynamics(RACER, 3, 0.002)
    cmd = np.array([[100.0, 50, 0, 0], [0.0, -50, 50, 5], [GRAVITY, 0, 0, 1e4]])
    setpoint = ctrl.motor_setpoints(cmd, np.zeros((3, 3)))
    assert setpoint.min() >= 0.0 and setpoint.max() <= RACER.max_motor_thrust
    assert setpoint[0].tolist() == [RACER.max_motor_thrust] * 4


def test_first_order_motor_lag():
    params = RACER.model_copy(update={"motor_time_constant": 0.02})
    dt = 0.002
    ctrl = DroneDynamics(params, 1, dt)
    start = ctrl.motor_thrust.copy()
    cmd = np.array([[params.max_collective_accel, 0, 0, 0]])
    ctrl.body_wrench(cmd, np.zeros((1, 3)))
    alpha = 1 - np.exp(-dt / 0.02)
    np.testing.assert_allclose(ctrl.motor_thrust, start + alpha * (params.max_motor_thrust - start))
    for _ in range(200):
        ctrl.body_wrench(cmd, np.zeros((1, 3)))
    np.testing.assert_allclose(ctrl.motor_thrust, params.max_motor_thrust, rtol=1e-6)
    ctrl.reset(np.array([0]))
    np.testing.assert_allclose(ctrl.motor_thrust, start)


def test_non_finite_actions_name_the_env_indices():
    a = np.zeros((5, 4))
    a[1, 2] = np.nan
    a[4, 0] = np.inf
    with pytest.raises(IcarusUserError, match=r"env indices \[1, 4\]"):
        check_actions_finite(a)


def test_closed_form_mixer_inverts_the_allocation_matrix():
    rng = np.random.default_rng(3)
    motors = rng.uniform(0.5, 3.0, (20, 4))
    thrust, torque = wrench_from_motors(motors, np.full((20, 1), RACER.arm_length),
                                        np.full((20, 1), RACER.yaw_torque_coeff))
    np.testing.assert_allclose(np.column_stack([thrust, torque]), motors @ mixer_matrix(RACER).T)
    big = RACER.model_copy(update={"thrust_to_weight": 50.0})  # nothing clips
    b = DroneDynamics(big, 20, 0.002).batch
    np.testing.assert_allclose(mix(thrust, torque, b.arm, b.yaw_torque_coeff, b.idle_motor_thrust,
                                   b.max_motor_thrust, airmode=False), motors)


def test_presets():
    assert set(PRESETS) == {"racer", "crazyflie", "aigp"}
    assert RACER.mass == 0.85 and RACER.thrust_to_weight == 3.3
    assert CRAZYFLIE.mass == 0.027 and CRAZYFLIE.inertia == (1.4e-5, 1.4e-5, 2.17e-5)
    with pytest.raises(IcarusUserError, match="did you mean 'racer'"):
        get_preset("racr")
