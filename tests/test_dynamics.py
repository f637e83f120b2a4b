"""The drone model's effects against closed forms.

Drag, motors, idle thrust, latency, PID, airmode and the IMU."""

import numpy as np
import pytest

import icarus
from icarus.control import command_to_action
from icarus.drone import RACER, DroneParams
from icarus.dynamics import DroneDynamics
from icarus.dynamics.mixer import wrench_from_motors
from icarus.dynamics.reference import simulate
from icarus.observation import OBS_LAYOUT
from icarus.parity import PARITY_TRACK
from icarus.state import GRAVITY, DroneState

DT = 0.002  # 500 Hz physics
IMU = OBS_LAYOUT["imu_specific_force"]


def _drone(**fields):
    return DroneParams.model_validate({**RACER.to_dict(), "name": "test", **fields})


def _hover_start(num: int = 1, z: float = 100.0) -> DroneState:
    state = DroneState.zeros(num)
    state.position[:, 2] = z
    return state


def test_terminal_speed_is_sqrt_g_over_k_with_quadratic_drag():
    k = 0.5
    drone = _drone(drag_quadratic=(0.0, 0.0, k))
    commands = np.zeros((250, 4))  # 5 s at zero thrust (no idle): falling level
    flight = simulate(drone, commands, _hover_start())
    vz = flight.states.velocity[-1, 0, 2]
    assert vz == pytest.approx(-np.sqrt(GRAVITY / k), rel=1e-3)
    assert flight.specific_force[-1, 0, 2] == pytest.approx(GRAVITY, rel=2e-3)  # drag holds it


def test_linear_drag_terminal_speed_and_body_frame():
    kl = 2.0
    drone = _drone(drag_linear=(kl, kl, kl))
    flight = simulate(drone, np.zeros((200, 4)), _hover_start())
    assert flight.states.velocity[-1, 0, 2] == pytest.approx(-GRAVITY / kl, rel=1e-3)
    # body frame: a drone yawed by 90 deg moving along world x feels drag along its body -y
    dyn = DroneDynamics(_drone(drag_linear=(1.0, 3.0, 1.0)), 1, DT)
    yaw90 = np.array([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    force, _ = dyn.step(np.array([[0.0, 0, 0, 0]]), yaw90, np.array([[2.0, 0.0, 0.0]]),
                        np.zeros((1, 3)))
    motors = dyn.motor_thrust.sum()
    np.testing.assert_allclose(force[0], [-3.0 * 2.0 * RACER.mass, 0.0, motors], atol=1e-12)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_motor_step_reaches_63_percent_at_its_time_constant(direction):
    tau_up, tau_down = 0.02, 0.04
    dyn = DroneDynamics(_drone(motor_time_constant=tau_up, motor_time_constant_down=tau_down),
                        1, DT)
    start = dyn.motor_thrust[0, 0]
    target = RACER.max_motor_thrust if direction == "up" else 0.0
    thrust_cmd = RACER.max_collective_accel if direction == "up" else 0.0
    tau = tau_up if direction == "up" else tau_down
    for _ in range(int(round(tau / DT))):
        dyn.step_motors(np.array([[thrust_cmd, 0, 0, 0]]), np.zeros((1, 3)))
    fraction = (dyn.motor_thrust[0, 0] - start) / (target - start)
    assert fraction == pytest.approx(1 - np.exp(-1), abs=1e-12)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_rotor_speed_motors_lag_the_speed_and_thrust_goes_with_its_square(direction):
    """motor_model = "rotor_speed": the normalized rotor speed sqrt(f / f_max) reaches
    63.2 % of its change at the time constant, so a cut to zero leaves exp(-2) = 13.5 % of
    the hover thrust after tau (the thrust model leaves exp(-1) = 36.8 %)."""
    tau = 0.03
    dyn = DroneDynamics(_drone(motor_time_constant=tau, motor_model="rotor_speed"), 1, DT)
    f_max = RACER.max_motor_thrust
    s0 = np.sqrt(dyn.motor_thrust[0, 0] / f_max)
    target = 1.0 if direction == "up" else 0.0
    thrust_cmd = RACER.max_collective_accel if direction == "up" else 0.0
    for _ in range(int(round(tau / DT))):
        dyn.step_motors(np.array([[thrust_cmd, 0, 0, 0]]), np.zeros((1, 3)))
    s = np.sqrt(dyn.motor_thrust[0, 0] / f_max)
    assert (s - s0) / (target - s0) == pytest.approx(1 - np.exp(-1), abs=1e-12)
    if direction == "down":
        assert dyn.motor_thrust[0, 0] / (s0 ** 2 * f_max) == pytest.approx(np.exp(-2), abs=1e-12)
    assert "rotor-speed lag" in _drone(motor_time_constant=tau, motor_model="rotor_speed").effects()


def test_motor_lag_down_defaults_to_up():
    assert _drone(motor_time_constant=0.03).motor_time_constant_falling == 0.03


def test_rate_step_starts_exactly_command_latency_later():
    latency = 0.010  # 5 physics steps
    dyn = DroneDynamics(_drone(command_latency=latency, thrust_latency=0.015), 1, DT)
    roll, thrust = [], []
    for _ in range(12):
        t, torque = dyn.body_wrench(np.array([[2 * GRAVITY, 3.0, 0, 0]]), np.zeros((1, 3)))
        roll.append(torque[0, 0])
        thrust.append(t[0])
    first_roll = next(i for i, v in enumerate(roll) if abs(v) > 1e-9)
    assert first_roll == round(latency / DT)
    hover = RACER.mass * GRAVITY
    first_thrust = next(i for i, v in enumerate(thrust) if abs(v - hover) > 1e-9)
    assert first_thrust == 8  # 15 ms = 7.5 steps, halves round up
    dyn.reset(np.array([0]))  # the queue is per drone and cleared on reset
    _, torque = dyn.body_wrench(np.array([[GRAVITY, 3.0, 0, 0]]), np.zeros((1, 3)))
    assert abs(torque[0, 0]) < 1e-12


def test_latency_queue_is_per_drone():
    dyn = DroneDynamics(_drone(command_latency=0.004), 2, DT)
    dyn.body_wrench(np.array([[GRAVITY, 3.0, 0, 0], [GRAVITY, 3.0, 0, 0]]), np.zeros((2, 3)))
    dyn.reset(np.array([1]))
    for _ in range(1):
        _, torque = dyn.body_wrench(np.array([[GRAVITY, 0, 0, 0]] * 2), np.zeros((2, 3)))
    _, torque = dyn.body_wrench(np.array([[GRAVITY, 0, 0, 0]] * 2), np.zeros((2, 3)))
    assert torque[0, 0] > 0.01 and abs(torque[1, 0]) < 1e-12  # drone 0 gets its old command


def test_free_fall_is_reduced_by_exactly_the_idle_thrust():
    idle = 0.05
    drone = _drone(idle_thrust_fraction=idle)
    env = icarus.make_env("mujoco", PARITY_TRACK, seed=0, drone=drone, start_position_noise=0.0,
                          start_yaw_noise=0.0, episode_time=60.0)
    obs, _ = env.reset(seed=0)
    z0 = float(obs[0, 2])
    steps = 20
    for _ in range(steps):
        obs, *_ = env.step(np.array([[-1.0, 0, 0, 0]]))
    t = steps * env.control_dt
    accel = 2.0 * (float(obs[0, 2]) - z0) / t**2
    expected = -GRAVITY + idle * drone.thrust_to_weight * GRAVITY
    assert accel == pytest.approx(expected, rel=1e-2)
    assert obs[0, IMU][2] == pytest.approx(idle * drone.thrust_to_weight * GRAVITY, rel=1e-6)
    env.close()


def test_idle_thrust_that_cannot_descend_is_rejected():
    with pytest.raises(ValueError, match="never descend"):
        _drone(idle_thrust_fraction=0.4)


def _roll_torque(drone, omega_cmd: float) -> tuple[float, float]:
    dyn = DroneDynamics(drone, 1, DT)
    command = np.array([[drone.max_collective_accel, omega_cmd, 0, 0]])
    motors = dyn.motor_setpoints(command, np.zeros((1, 3)))
    thrust, torque = wrench_from_motors(motors, dyn.batch.arm, dyn.batch.yaw_torque_coeff)
    return float(torque[0, 0]), float(thrust[0])


def test_full_throttle_roll_keeps_its_torque_under_airmode():
    rate = 3.0
    asked = RACER.inertia[0] * RACER.rate_gain[0] * rate
    plain, plain_thrust = _roll_torque(_drone(), rate)
    air, air_thrust = _roll_torque(_drone(airmode=True), rate)
    assert air == pytest.approx(asked, rel=1e-9)  # the whole torque
    assert plain == pytest.approx(asked / 2, rel=1e-9)  # the saturated side gives none
    assert air_thrust < plain_thrust  # paid for with collective thrust


def test_airmode_gives_way_yaw_first_then_roll_pitch():
    drone = _drone(airmode=True)
    dyn = DroneDynamics(drone, 1, DT)
    f_max = drone.max_motor_thrust
    a = drone.arm_length / np.sqrt(2)
    # a roll torque using 80 % of the motor range plus a large yaw torque
    roll = 0.8 * f_max * a
    torque = np.array([[roll, 0.0, 1.0]])
    accel = (torque / np.asarray(drone.inertia))[0]
    command = np.array([[GRAVITY, *(accel / np.asarray(drone.rate_gain))]])
    motors = dyn.motor_setpoints(command, np.zeros((1, 3)))
    _, got = wrench_from_motors(motors, dyn.batch.arm, dyn.batch.yaw_torque_coeff)
    assert got[0, 0] == pytest.approx(roll, rel=1e-9)  # roll kept in full
    assert 0 < got[0, 2] < 1.0  # yaw gave way
    assert motors.min() >= 0 and motors.max() <= f_max + 1e-12


def test_pid_without_i_and_d_is_the_first_order_loop():
    pid = DroneDynamics(_drone(rate_controller="pid"), 1, DT)
    first = DroneDynamics(_drone(), 1, DT)
    w = np.array([[1.0, -2.0, 0.5]])
    cmd = np.array([[GRAVITY, 3.0, 1.0, -1.0]])
    np.testing.assert_allclose(pid.motor_setpoints(cmd, w), first.motor_setpoints(cmd, w))


def test_pid_integral_removes_a_steady_error_and_is_clamped():
    drone = _drone(rate_controller="pid", rate_integral_gain=(400.0, 400.0, 400.0),
                   rate_integral_limit=0.2)
    dyn = DroneDynamics(drone, 1, DT)
    dyn.reset(np.array([0]), np.zeros((1, 3)))
    cmd = np.array([[GRAVITY, 1.0, 0, 0]])
    for _ in range(1000):
        dyn.motor_setpoints(cmd, np.zeros((1, 3)))  # the error never closes: winds up
    assert dyn.rate_loop.integral[0, 0] == pytest.approx(0.2)
    # the D term acts on the measurement: a setpoint step alone gives no derivative kick
    dyn = DroneDynamics(_drone(rate_controller="pid", rate_derivative_gain=(1.0, 1.0, 1.0)), 1, DT)
    dyn.reset(np.array([0]), np.zeros((1, 3)))
    no_d = DroneDynamics(_drone(), 1, DT)
    np.testing.assert_allclose(dyn.motor_setpoints(cmd, np.zeros((1, 3))),
                               no_d.motor_setpoints(cmd, np.zeros((1, 3))))


def test_first_order_with_pid_gains_is_an_error():
    with pytest.raises(ValueError, match="rate_controller = 'pid'"):
        _drone(rate_integral_gain=(1.0, 0.0, 0.0))


def _fly(drone, commands, backend="mujoco"):
    env = icarus.make_env(backend, PARITY_TRACK, seed=0, drone=drone, start_position_noise=0.0,
                          start_yaw_noise=0.0, episode_time=60.0)
    env.reset(seed=0)
    start = env.physics_state()
    actions = command_to_action(commands, drone)
    imu = []
    for k in range(commands.shape[0]):
        obs, *_ = env.step(actions[k:k + 1])
        imu.append(obs[0, IMU].astype(np.float64))
    env.close()
    return start, np.array(imu)


def test_imu_reads_the_specific_force_while_rotating():
    """8 rad/s roll at 1.5 g: the accelerometer reads [0, 0, 14.72], not a rotated difference."""
    commands = np.tile([1.5 * GRAVITY, 8.0, 0.0, 0.0], (15, 1))
    _, imu = _fly(RACER, commands)
    np.testing.assert_allclose(imu[5:], np.tile([0.0, 0.0, 1.5 * GRAVITY], (10, 1)), atol=1e-4)


def test_imu_with_drag_matches_the_reference_model():
    drone = _drone(drag_linear=(0.3, 0.3, 0.2), drag_quadratic=(0.05, 0.05, 0.08))
    commands = np.tile([1.5 * GRAVITY, 4.0, -2.0, 1.0], (40, 1))
    start, imu = _fly(drone, commands)
    reference = simulate(drone, commands, start)
    np.testing.assert_allclose(imu, reference.specific_force[:, 0], atol=1e-4)  # float32 obs
    assert np.abs(imu[-1, :2]).max() > 0.05  # drag really shows on the body x/y axes


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_imu_at_hover_reads_g(backend):
    commands = np.tile([GRAVITY, 0.0, 0.0, 0.0], (10, 1))
    _, imu = _fly(_drone(drag_quadratic=(0.05, 0.05, 0.05)), commands, backend)
    np.testing.assert_allclose(imu, np.tile([0.0, 0.0, GRAVITY], (10, 1)), atol=1e-4)


def test_a_batch_of_different_drones_flies_each_as_alone():
    """Rows of a DroneBatch may differ (randomization): each row behaves as its own drone."""
    from icarus.dynamics import DroneBatch

    drones = [_drone(), _drone(arm_length=0.2, yaw_torque_coeff=0.02, mass=1.1, airmode=False)]
    rows = [DroneBatch.from_params(d, 1) for d in drones]
    batch = DroneBatch(**{k: np.concatenate([r.arrays()[k] for r in rows])
                          for k in rows[0].arrays()})
    mixed = DroneDynamics(drones[0], 2, DT, batch=batch)
    command = np.array([[1.2 * GRAVITY, 2.0, -1.0, 0.5]] * 2)
    omega = np.array([[0.3, 0.1, -0.2]] * 2)
    together = mixed.body_wrench(command, omega)
    for i, drone in enumerate(drones):
        alone = DroneDynamics(drone, 1, DT).body_wrench(command[:1], omega[:1])
        np.testing.assert_allclose(together[0][i], alone[0][0], rtol=1e-12)
        np.testing.assert_allclose(together[1][i], alone[1][0], rtol=1e-12, atol=1e-15)
