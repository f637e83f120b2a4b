"""The crazyflow plugin (plugins/icarus-crazyflow): a real third-party simulator as a backend.

Skipped where the plugin is not installed (``make setup`` installs it).
"""

import numpy as np
import pytest

pytest.importorskip("icarus_crazyflow")

import icarus  # noqa: E402
from icarus.control import command_to_action  # noqa: E402
from icarus.state import GRAVITY  # noqa: E402


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    import os

    cwd = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cf"))  # nothing may land in the working directory
    try:
        made = icarus.make_env("crazyflow", "straight-3", num_envs=2, seed=0,
                               start_position_noise=0.0, start_yaw_noise=0.0, episode_time=60)
        assert os.listdir(".") == [], "the plugin wrote into the working directory"
    finally:
        os.chdir(cwd)
    yield made
    made.close()


def test_registered_with_its_own_drone_file():
    from icarus.registry import get_backend

    cls = get_backend("crazyflow")
    assert cls.default_drone.endswith("cf21B_500.toml")
    drone = icarus.drone.resolve_drone(cls.default_drone)
    assert drone.idle_thrust_fraction > 0.05 and drone.motor_time_constant > 0.05


def test_reset_starts_the_rotors_at_hover_and_holds(env):
    obs, _ = env.reset(seed=0)
    actions = np.tile([[env.drone.hover_action, 0, 0, 0]], (2, 1)).astype(np.float32)
    z0 = obs[:, 2].copy()
    for _ in range(25):
        obs, *_ = env.step(actions)
    np.testing.assert_allclose(obs[:, 2], z0, atol=0.01)  # no drop from rotors at 0 RPM
    np.testing.assert_allclose(obs[:, 14], GRAVITY, atol=0.05)  # accelerometer reads +g


def test_body_rates_follow_flu_and_are_not_levelled(env):
    env.reset(seed=0)
    command = np.array([[GRAVITY, 2.0, 0.0, 0.0], [GRAVITY, 0.0, 0.0, -2.0]])
    actions = command_to_action(command, env.drone).astype(np.float32)
    for _ in range(10):
        obs, *_ = env.step(actions)
    rates = obs[:, 9:12]
    assert rates[0, 0] > 1.5 and abs(rates[0, 1]) < 0.3  # roll right (FLU +x)
    assert rates[1, 2] < -1.5  # yaw clockwise
    # with the attitude terms off, a held rate keeps turning: 0.2 s at 2 rad/s is ~0.3 rad
    assert obs[0, 6] > 0.25


def test_backend_options_pick_the_airframe():
    with pytest.raises(icarus.errors.IcarusUserError, match="backend_options"):
        icarus.make_env("crazyflow", backend_options={"drone": 5})


def test_the_shipped_crazyflow_pilot_flies_crazyflow():
    """Trained only on MuJoCo (the sysid-fitted drone, randomized); flown on crazyflow."""
    from icarus.evaluation import evaluate, summarize
    from icarus.policies.loader import load_policy
    from icarus.registry import get_backend

    drone = get_backend("crazyflow").default_drone
    results = evaluate(lambda n: icarus.make_env("crazyflow", "straight-3", num_envs=n, seed=5,
                                                 drone=drone),
                       lambda env: load_policy("crazyflow-straight3", env), episodes=20, seed=5)
    assert summarize(results, {})["metrics"]["success_rate_pct"] >= 90.0


def test_parity_with_mujoco_is_a_figure_not_a_pass_mark_for_a_simulator():
    """crazyflow flies its own airframe and rate loop: --parity reports the gap and the
    run still passes (an engine backend outside the tolerance would fail)."""
    from typer.testing import CliRunner

    from icarus.cli import app

    result = CliRunner().invoke(app, ["check-backend", "crazyflow", "--check", "spaces",
                                      "--parity"])
    assert result.exit_code == 0, result.stdout
    assert "FAIL parity" in result.stdout and "informational" in result.stdout
