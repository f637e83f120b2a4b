"""Domain randomization: ranges, seeded per-episode draws, engines and drone model follow."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import icarus
from icarus.cli import app
from icarus.config import load_run_config
from icarus.dynamics.randomize import RandomizeConfig
from icarus.errors import IcarusUserError
from icarus.parity import compare_backends

EVERYTHING = {
    "mass": 0.2, "inertia": 0.2, "thrust_to_weight": [2.5, 4.0],
    "idle_thrust_fraction": [0.0, 0.05], "drag_linear": [0.0, 0.3], "drag_quadratic": [0.0, 0.1],
    "motor_time_constant": [0.01, 0.05], "command_latency": [0.0, 0.02],
    "thrust_latency": [0.0, 0.03], "rate_gain": 0.3, "imu_accel_noise": [0.0, 0.3],
    "imu_gyro_noise": [0.0, 0.05], "imu_accel_bias": 0.3, "imu_gyro_bias": [-0.02, 0.02],
}


def _env(backend="mujoco", randomize=None, num_envs=64, **overrides):
    return icarus.make_env(backend, "straight-3", num_envs=num_envs, seed=7,
                           randomize=EVERYTHING if randomize is None else randomize, **overrides)


def test_ranges_relative_and_absolute():
    cfg = RandomizeConfig(mass=0.1, thrust_to_weight=[4.0, 6.0])
    assert cfg.mass == 0.1 and cfg.thrust_to_weight == (4.0, 6.0)
    assert cfg.active == ["mass", "thrust_to_weight"]
    for bad, match in (({"mass": 1.5}, r"\[0, 1\)"), ({"mass": [2.0, 1.0]}, "above high"),
                       ({"drag_linear": [-1.0, 1.0]}, "negative"), ({"mass": [1.0]}, "low, high"),
                       ({"masss": 0.1}, "Extra inputs")):
        with pytest.raises(ValueError, match=match):
            RandomizeConfig(**bad)


def test_impossible_drones_are_refused_by_name():
    with pytest.raises(IcarusUserError, match="thrust/weight <= 1"):
        _env(randomize={"thrust_to_weight": [0.9, 2.0]})
    with pytest.raises(IcarusUserError, match="never descend"):
        _env(randomize={"idle_thrust_fraction": [0.2, 0.35]})


def test_draws_are_seeded_per_episode_within_range_and_in_info():
    env = _env()
    env.reset(seed=3)
    first = env.randomization()
    assert set(first) >= {"mass", "thrust_to_weight", "rate_latency", "motor_tau_up",
                          "imu_accel_bias"}
    lo, hi = 0.8 * icarus.drone.RACER.mass, 1.2 * icarus.drone.RACER.mass
    assert (first["mass"] >= lo).all() and (first["mass"] <= hi).all()
    assert first["mass"].std() > 0.02  # each drone its own draw
    assert ((first["thrust_to_weight"] >= 2.5) & (first["thrust_to_weight"] <= 4.0)).all()
    np.testing.assert_array_equal(env.drone_batch.mass, first["mass"])
    again = _env()
    again.reset(seed=3)
    for name, value in first.items():
        np.testing.assert_array_equal(value, again.randomization()[name])
    _, _, _, _, info = env.step(np.zeros((64, 4), np.float32))
    np.testing.assert_array_equal(info["randomization"]["mass"], first["mass"])
    env.reset(seed=4)
    assert not np.array_equal(env.randomization()["mass"], first["mass"])  # new episodes


def test_randomization_leaves_the_start_poses_of_a_seed_unchanged():
    plain = _env(randomize={}, start_position_noise=0.3)
    varied = _env(start_position_noise=0.3)
    np.testing.assert_array_equal(plain.reset(seed=5)[0][:, :3], varied.reset(seed=5)[0][:, :3])


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_engines_fly_the_drawn_drone(backend):
    """Hovering at the nominal hover throttle climbs or sinks as each drone's drawn
    thrust/weight says: a = (T/W_drawn / T/W_nominal - 1) g, whatever its mass."""
    env = _env(backend, randomize={"mass": 0.3, "inertia": 0.3, "thrust_to_weight": [2.8, 3.8]},
               num_envs=8, start_position_noise=0.0)
    env.reset(seed=1)
    z0 = env.physics_state().position[:, 2].copy()
    actions = np.zeros((8, 4), np.float32)
    actions[:, 0] = env.drone.hover_action
    steps = 10
    for _ in range(steps):
        env.step(actions)
    t = steps * env.control_dt
    twr = env.drone_batch.thrust_to_weight[:, 0]
    expected = (twr / env.drone.thrust_to_weight - 1.0) * 9.81
    measured = 2 * (env.physics_state().position[:, 2] - z0) / t**2
    np.testing.assert_allclose(measured, expected, rtol=0.02, atol=0.01)
    if backend == "mujoco":
        np.testing.assert_allclose(env.physics.model.body_mass[1:], env.drone_batch.mass[:, 0])
        np.testing.assert_allclose(env.physics.model.dof_M0.reshape(8, 6)[:, 3:],
                                   env.drone_batch.inertia)
    env.close()


def test_parity_holds_with_every_field_randomized():
    result = compare_backends("mujoco", "pybullet", randomize=EVERYTHING)
    ok, problems = result.within()
    assert ok, problems


def test_drawn_latency_delays_each_drone_by_its_own_draw():
    env = _env(randomize={"command_latency": [0.0, 0.02], "thrust_latency": [0.0, 0.03]},
               num_envs=16)
    env.reset(seed=2)
    for field, delays in (("rate_latency", env.physics.dynamics.queue.rate_delay),
                          ("thrust_latency", env.physics.dynamics.queue.thrust_delay)):
        drawn = np.floor(getattr(env.drone_batch, field)[:, 0] / env.physics_dt + 0.5 + 1e-9)
        np.testing.assert_array_equal(delays, drawn.astype(int))
        assert len(set(drawn)) > 3


def test_imu_bias_and_noise_are_drawn_per_episode():
    env = _env(randomize={"imu_accel_bias": 0.5, "imu_gyro_noise": [0.1, 0.2]}, num_envs=32,
               start_position_noise=0.0, start_yaw_noise=0.0)
    obs, _ = env.reset(seed=0)
    imu = icarus.OBS_LAYOUT["imu_specific_force"]
    bias = env.randomization()["imu_accel_bias"]
    np.testing.assert_allclose(obs[:, imu] - [0, 0, 9.81], bias, atol=1e-5)  # at rest + bias
    assert (np.abs(bias) <= 0.5).all() and bias.std() > 0.1


def test_config_table_round_trips_and_eval_can_turn_it_off(tmp_path):
    path = tmp_path / "dr.toml"
    path.write_text("[env.randomize]\nmass = 0.1\nthrust_to_weight = [3.0, 3.6]\n")
    config = load_run_config(path)
    assert config.env.randomize.thrust_to_weight == (3.0, 3.6)
    saved = tmp_path / "saved.toml"
    saved.write_text(config.to_toml())
    assert load_run_config(saved) == config
    report = tmp_path / "eval.json"
    for extra, expected in (([], {"mass": 0.1, "thrust_to_weight": [3.0, 3.6]}),
                            (["--no-randomize"], {})):
        result = CliRunner().invoke(app, ["eval", "--config", str(path), "--episodes", "2",
                                          "--json", str(report), "--quiet", *extra])
        assert result.exit_code == 0, result.output
        assert json.loads(report.read_text())["randomize"] == expected
    path.write_text("[env.randomize]\nmass = 2.0\n")
    result = CliRunner().invoke(app, ["eval", "--config", str(path), "--episodes", "1"])
    assert isinstance(result.exception, IcarusUserError)
    assert "randomize.mass" in str(result.exception) and "2.0" in str(result.exception)


def test_tensorboard_gets_the_draws_of_the_rollout():
    """Through the SB3 adapter: finished episodes carry their draws, the metrics callback
    logs randomize/<field>/{mean,min,max}."""
    from stable_baselines3.common.logger import Logger

    from icarus.policies.sb3.vecenv import RaceVecEnv
    from icarus.training.callbacks import RaceMetricsCallback

    venv = RaceVecEnv(_env(randomize={"mass": 0.2}, num_envs=8, episode_time=0.1))
    venv.reset()
    callback = RaceMetricsCallback()
    logger = Logger(folder=None, output_formats=[])
    callback.model = SimpleNamespace(logger=logger)  # the logger SB3 gives through the model
    masses = []
    for _ in range(5):  # 5-step episodes: all end at step 5
        venv.step_async(np.zeros((8, 4), np.float32))
        _, _, dones, infos = venv.step_wait()
        masses += [infos[i]["randomization"]["mass"][0] for i in np.flatnonzero(dones)]
        callback.locals = {"dones": dones, "infos": infos}
        callback._on_step()
    callback._on_rollout_end()
    logged = logger.name_to_value
    assert len(masses) == 8
    assert logged["randomize/mass/mean"] == pytest.approx(np.mean(masses))
    assert logged["randomize/mass/min"] == pytest.approx(min(masses))
    assert logged["randomize/mass/max"] == pytest.approx(max(masses))
