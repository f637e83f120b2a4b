"""The crazyflow plugin (plugins/icarus-crazyflow): a real third-party simulator as a backend.

Skipped where the plugin is not installed (``make setup`` installs it).
"""

from pathlib import Path

import numpy as np
import pytest
from ci import require_module  # noqa: E402

# skipped where the plugin is not installed, a failure under CI (.ci/run sets ICARUS_CI=1)
icarus_crazyflow = require_module("icarus_crazyflow", "the crazyflow plugin is not installed")

from passmark import pass_mark  # noqa: E402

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


# the transfer benchmark's result of each shipped pilot (the straight-3 one was measured on
# uncommitted code, so results.md may not cite it; its rate still sets the pass mark)
RECORDED = {"crazyflow-straight3": "transfer-cf-straight3-seed0.json",
            "crazyflow-circle8": "transfer-cf-circle8-1lap-seed0.json"}


def _recorded_rate(result: str) -> float:
    import json

    path = Path(__file__).parents[1] / "benchmarks" / "results" / result
    seeds = json.loads(path.read_text())["results"]["crazyflow"].values()
    return min(m["success_rate_pct"] for m in seeds) / 100


@pytest.mark.parametrize("name,track", [("crazyflow-straight3", "straight-3"),
                                        ("crazyflow-circle8", "circle-8")])
def test_the_shipped_crazyflow_pilots_fly_crazyflow(name, track):
    """Trained only on MuJoCo (the sysid-fitted drone, randomized); flown on crazyflow with
    the drone file they were trained on (crazyflow's fitted file), a whole lap from the
    start. The benchmark flies 100 / 100 % of 100 laps per seed on both (results.md)."""
    from icarus.evaluation import evaluate, summarize
    from icarus.policies.loader import load_policy, pilot_file_meta
    from icarus.registry import get_backend

    drone = get_backend("crazyflow").default_drone
    # trained on today's drone file (its name alone is the same as the earlier fits')
    trained = icarus.drone.DroneParams.model_validate(pilot_file_meta(name)["drone_params"])
    assert trained.thrust_to_weight == pytest.approx(
        icarus.drone.resolve_drone(drone).thrust_to_weight, rel=1e-9)
    episode_time = pilot_file_meta(name)["env_defaults"]["episode_time"]
    episodes = 20
    results = evaluate(lambda n: icarus.make_env("crazyflow", track, num_envs=n, seed=5,
                                                 drone=drone, episode_time=episode_time),
                       lambda env: load_policy(name, env), episodes=episodes, seed=5)
    # the pass mark from the benchmark's rate on crazyflow (100 %: all 20)
    successes = round(summarize(results, {})["metrics"]["success_rate_pct"] * episodes / 100)
    assert successes >= pass_mark(_recorded_rate(RECORDED[name]), episodes)


def test_parity_with_mujoco_has_a_loose_bound_that_can_fail():
    """crazyflow flies its own airframe and rate loop: with its fitted drone file MuJoCo
    flies the same open-loop sequence within the simulator bound (0.1 m by 1 s: 28 mm
    measured), and with a drone file that does not describe it (the ideal crazyflie preset,
    290 mm) parity fails and the run exits 1."""
    from typer.testing import CliRunner

    from icarus.cli import app
    from icarus.conformance import SIMULATOR_PARITY_M

    assert SIMULATOR_PARITY_M == 0.1
    result = CliRunner().invoke(app, ["check-backend", "crazyflow", "--check", "parity"])
    assert result.exit_code == 0, result.stdout
    assert "PASS parity" in result.stdout and "bound 0.1 m" in result.stdout
    wrong = CliRunner().invoke(app, ["check-backend", "crazyflow", "--check", "parity",
                                     "--drone", "crazyflie"])
    assert wrong.exit_code == 1, wrong.stdout
    assert "FAIL parity" in wrong.stdout and "informational" not in wrong.stdout


@pytest.fixture(scope="module")
def fitted_on_crazyflow():
    """`icarus sysid` on crazyflow as the shipped file was made: labelled `crazyflie` (whose
    full command asks for more thrust than the cf21B_500's motors give), from the shipped
    guess."""
    from icarus.drone import get_preset, resolve_drone
    from icarus.sysid import identify

    return identify("crazyflow", get_preset("crazyflie"), resolve_drone(GUESS),
                    seconds_scale=0.6)


GUESS = str(Path(icarus_crazyflow.__file__).with_name("cf21B_500-guess.toml"))


def _crazyflow_truth() -> dict:
    from crazyflow.drones import Drone
    from crazyflow.dynamics import Dynamics, load_params

    return load_params(Dynamics.first_principles, Drone.cf21B_500)


def test_the_guess_has_crazyflows_airframe_geometry():
    """Mass, inertia and arm are not identifiable from mass-normalized data: the fit keeps
    the guess's, so the shipped guess carries crazyflow's own (its X arm: L to the body
    axes is arm / sqrt 2). The crazyflie preset's (27 g, 2.0's inertia) gave the airframe
    25-40 % too much roll and pitch authority at full throttle."""
    from icarus.drone import resolve_drone

    truth, guess = _crazyflow_truth(), resolve_drone(GUESS)
    assert guess.mass == pytest.approx(float(truth["mass"]))
    np.testing.assert_allclose(guess.inertia, np.diag(np.asarray(truth["J"])), rtol=1e-9)
    assert guess.arm_length / np.sqrt(2) == pytest.approx(float(truth["L"]), rel=1e-3)


@pytest.mark.slow
def test_sysid_recovers_crazyflows_own_airframe(fitted_on_crazyflow):
    """The fit sees only reset/step and the observation; crazyflow's own parameter file is
    the truth: the motors' thrust range (thrust_min, thrust_max per motor over its 43.4 g)
    and its drag matrix, within 5 %. The thrust range is the saturated one: the
    `crazyflie` label's full command is 2.25 g, the airframe gives 1.88 g."""
    truth = _crazyflow_truth()
    mass = float(truth["mass"])
    max_accel = 4 * float(truth["thrust_max"]) / mass
    idle_accel = 4 * float(truth["thrust_min"]) / mass
    drag = -np.diag(np.asarray(truth["drag_matrix"], dtype=np.float64)) / mass
    result = fitted_on_crazyflow[1]
    fitted = result.drone
    assert fitted.max_collective_accel == pytest.approx(max_accel, rel=0.05)
    assert fitted.idle_thrust_fraction * fitted.max_collective_accel == pytest.approx(
        idle_accel, rel=0.05)
    np.testing.assert_allclose(fitted.drag_linear, drag, rtol=0.05)
    assert result.values["thrust_saturation"] < 0.9
    # the reference of a described backend (icarus.sysid.quality): its own fit passes
    from icarus.sysid.quality import judge_fit

    verdict = judge_fit(result, label_is_truth=False)
    assert verdict["ok"], verdict["reasons"]


@pytest.mark.slow
def test_the_fit_replays_as_fitted(fitted_on_crazyflow):
    """What `--plot` draws is the fitted model's flight: its residuals are the reported ones
    (re-flying the written file's fields instead would map the recorded actions with the
    saturated range and sit 1.5 m/s^2 low on the accelerometer)."""
    from icarus.drone import resolve_drone

    rec, result = fitted_on_crazyflow
    spec, gyro = result.prediction(rec, resolve_drone(GUESS))
    res = spec[rec.valid] - rec.specific_force[1:][rec.valid]
    assert np.sqrt(np.mean(res[:, 2] ** 2)) == pytest.approx(
        result.residual_rms["specific_force_z"], rel=1e-9)
    assert abs(res[:, 2].mean()) < 0.1


@pytest.mark.slow
def test_the_shipped_drone_file_is_what_sysid_fits_today(fitted_on_crazyflow):
    """The plugin's cf21B_500.toml is this fit (tests/test_contract.py runs every check on
    crazyflow with that file, and none is a known deviation any more)."""
    from icarus.drone import resolve_drone
    from icarus.registry import get_backend

    cls = get_backend("crazyflow")
    assert cls.known_deviations == {}
    shipped, fitted = resolve_drone(cls.default_drone), fitted_on_crazyflow[1].drone
    for name in ("thrust_to_weight", "idle_thrust_fraction", "motor_time_constant",
                 "motor_time_constant_down", "command_latency", "thrust_latency"):
        assert getattr(shipped, name) == pytest.approx(getattr(fitted, name), rel=0.01), name
    np.testing.assert_allclose(shipped.drag_linear, fitted.drag_linear, rtol=0.01)
    np.testing.assert_allclose(shipped.rate_gain, fitted.rate_gain, rtol=0.01)
