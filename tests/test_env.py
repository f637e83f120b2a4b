"""Episodes and vector semantics of DroneRacingEnv (on the MuJoCo backend)."""

import gymnasium as gym
import numpy as np
import pydantic
import pytest
from gymnasium.vector import AutoresetMode

import icarus
from icarus.backends.mujoco import MujocoPhysics
from icarus.backends.pybullet import PybulletPhysics
from icarus.env import DroneRacingEnv
from icarus.errors import IcarusUserError
from icarus.policies.scripted import ScriptedPilot


def hover_actions(env):
    a = np.zeros((env.num_envs, 4), np.float32)
    a[:, 0] = env.drone.hover_action
    return a


def test_autoreset_mode_is_declared_same_step():
    env = icarus.make_env("mujoco", num_envs=2)
    assert env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP


def test_time_limit_truncates_and_autoresets_in_the_same_step():
    env = icarus.make_env("mujoco", "straight-3", num_envs=2, seed=0, episode_time=0.5,
                          start_position_noise=0.0, start_yaw_noise=0.0)
    first, _ = env.reset()
    for step in range(25):
        obs, _, term, trunc, info = env.step(hover_actions(env))
        if step < 24:
            assert not (term.any() or trunc.any())
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all()
    assert info["final_obs"][0, 37] == pytest.approx(1.0)  # time fraction of the old episode
    np.testing.assert_allclose(obs, first, atol=1e-6)  # already the next episode's start
    assert info["crash_cause"].tolist() == ["none", "none"]
    assert np.isnan(info["lap_time"]).all()


def first_episodes(env, policy, max_steps=1500):
    """Per-env info values at the end of each env's first episode."""
    obs, _ = env.reset()
    final = {}
    ended = np.zeros(env.num_envs, dtype=bool)
    for _ in range(max_steps):
        obs, _, term, trunc, info = env.step(policy(obs))
        new = (term | trunc) & ~ended
        for key in ("success", "gates_passed", "lap_time", "speed_at_gates_sum", "crash_cause",
                    "start_gate"):
            buffer = final.setdefault(key, np.empty(env.num_envs, dtype=info[key].dtype))
            buffer[new] = info[key][new]
        ended |= new
        if ended.all():
            return final
    raise AssertionError("episodes did not end")


def test_completion_reports_gates_and_lap_time():
    env = icarus.make_env("mujoco", "straight-3", num_envs=3, seed=1)
    info = first_episodes(env, ScriptedPilot(env.drone))
    assert info["success"].all()
    assert info["gates_passed"].tolist() == [3, 3, 3]
    assert (info["lap_time"] > 2.0).all() and (info["lap_time"] < 6.0).all()
    assert info["speed_at_gates_sum"].min() > 3 * 2.0  # passes at several m/s


def test_falling_is_a_ground_crash():
    env = icarus.make_env("mujoco", "straight-3", num_envs=1, seed=0)
    env.reset()
    a = hover_actions(env)
    a[:, 0] = -1.0
    for _ in range(100):
        obs, reward, term, trunc, info = env.step(a)
        if term[0]:
            break
    assert term[0] and info["crash_cause"][0] == "ground" and info["crashed"][0]
    assert info["reward_components"]["crash"][0] < 0


def test_random_start_gate_starts_just_past_a_gate():
    env = icarus.make_env("mujoco", "straight-5", num_envs=64, seed=3, random_start_gate=True,
                          start_position_noise=0.0, start_yaw_noise=0.0)
    obs, _ = env.reset()
    _, _, _, _, info = env.step(hover_actions(env))
    start = info["start_gate"]
    assert set(start.tolist()) == {0, 1, 2, 3, 4}  # course index 0 = the start pose
    x = obs[:, 0]
    at_gate = start > 0
    np.testing.assert_allclose(x[at_gate], 5.0 * start[at_gate] + 0.5, atol=1e-5)
    np.testing.assert_allclose(obs[at_gate, 36], start[at_gate] / 5)  # progress
    rel = obs[at_gate, 18]  # next gate 4.5 m ahead
    np.testing.assert_allclose(rel, 4.5, atol=1e-4)


def test_non_finite_actions_are_an_error_naming_envs():
    env = icarus.make_env("mujoco", num_envs=3)
    env.reset()
    a = hover_actions(env)
    a[2, 1] = np.nan
    with pytest.raises(IcarusUserError, match=r"env indices \[2\]"):
        env.step(a)


def test_wrong_action_shape_is_an_error():
    env = icarus.make_env("mujoco", num_envs=3)
    env.reset()
    with pytest.raises(IcarusUserError, match=r"expected \(3, 4\)"):
        env.step(np.zeros((2, 4)))


def test_physics_rates_are_configurable_and_checked():
    env = icarus.make_env("mujoco", physics_hz=240, control_hz=30)
    assert env.substeps == 8 and env.control_dt == pytest.approx(1 / 30)
    with pytest.raises(IcarusUserError, match="whole multiple"):
        icarus.make_env("mujoco", physics_hz=500, control_hz=30)
    with pytest.raises(IcarusUserError, match="episode_time"):
        icarus.make_env("mujoco", episode_time=float("nan"))
    with pytest.raises(IcarusUserError, match="unknown key"):
        icarus.make_env("mujoco", episode_tme=3.0)


class PoisonedPhysics(MujocoPhysics):
    """Reports a NaN state for env 1 after a few steps: a physics blow-up."""

    steps_taken = 0

    def step(self, command):
        super().step(command)
        self.steps_taken += 1
        if self.steps_taken == 5:
            self._qvel[1, 0] = np.nan  # the engine blows up for drone 1


def test_non_finite_state_ends_that_episode_cleanly():
    env = DroneRacingEnv(track="straight-3", num_envs=3, seed=0, physics=PoisonedPhysics)
    env.reset()
    for _ in range(5):
        obs, reward, term, trunc, info = env.step(hover_actions(env))
    assert term.tolist() == [False, True, False]
    assert info["crash_cause"][1] == "non_finite_state"
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert np.isfinite(info["final_obs"]).all()


def test_gymnasium_make_vec():
    env = gym.make_vec("icarus/Race-v0", num_envs=2, backend="mujoco", track="circle-8", seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 39)
    obs, *_ = env.step(hover_actions(env))
    assert obs.shape == (2, 39)


def test_crazyflie_preset_flies_the_same_env():
    env = icarus.make_env("mujoco", "straight-3", num_envs=2, seed=0, drone="crazyflie")
    info = first_episodes(env, ScriptedPilot(env.drone))
    assert info["success"].all(), info["crash_cause"]


def test_start_noise_that_reaches_the_ground_is_rejected():
    with pytest.raises(IcarusUserError, match="start_position_noise = 1.5 m"):
        icarus.make_env("mujoco", "straight-3", start_position_noise=1.5)
    # hover starts at 0.5 m: 0.3 m of noise would reach the 0.15 m crash height
    with pytest.raises(IcarusUserError, match="below 0.35 m"):
        icarus.make_env("mujoco", "hover", start_position_noise=0.4)


def test_hover_success_counts_as_the_target_reached():
    from icarus.evaluation import evaluate, summarize

    results = evaluate(lambda n: icarus.make_env("mujoco", "hover", num_envs=n, seed=0,
                                                 episode_time=4.0),
                       lambda env: ScriptedPilot(env.drone, hover=True), episodes=3)
    report = summarize(results, {})
    assert report["metrics"]["success_rate_pct"] == 100.0
    assert report["metrics"]["gates_completed_pct"] == 100.0


def test_random_start_on_a_lapped_track_draws_from_the_first_lap():
    track = icarus.get_track("circle-4").model_copy(update={"laps": 3})
    env = icarus.make_env("mujoco", track, num_envs=256, seed=0, random_start_gate=True)
    env.reset()
    _, _, _, _, info = env.step(hover_actions(env))
    assert set(info["start_gate"].tolist()) == {0, 1, 2, 3, 4}  # start pose, gates 0..3


def test_lap_time_only_for_a_whole_course():
    env = icarus.make_env("mujoco", "straight-3", num_envs=32, seed=0, random_start_gate=True,
                          start_position_noise=0.0, start_yaw_noise=0.0)
    info = first_episodes(env, ScriptedPilot(env.drone))
    assert info["success"].all()
    whole = info["start_gate"] == 0
    assert whole.any() and (~whole).any()
    assert np.isfinite(info["lap_time"][whole]).all()
    assert np.isnan(info["lap_time"][~whole]).all()


class BlowUpMidStep(MujocoPhysics):
    """Drone 1's velocity turns NaN in the middle of a control period, once."""

    blown = False

    def step(self, command):
        if not self.blown:
            self.blown = True
            self._qvel[1, 3] = np.nan  # the next mj_step integrates a NaN for drone 1 only
        super().step(command)


class BlowUpMidStepPybullet(PybulletPhysics):
    """The same on PyBullet: drone 1's angular velocity is NaN when the period starts."""

    blown = False

    def step(self, command):
        if not self.blown:
            self.blown = True
            self._reset_velocity(self._bodies[1], [0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0])
            self._fresh = False
        super().step(command)


@pytest.mark.parametrize("broken, healthy", [(BlowUpMidStep, MujocoPhysics),
                                             (BlowUpMidStepPybullet, PybulletPhysics)])
def test_a_blow_up_stays_in_its_own_env(tmp_path, monkeypatch, broken, healthy):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its NaN warning to MUJOCO_LOG.TXT in the cwd
    env = DroneRacingEnv(track="straight-3", num_envs=3, seed=0, start_position_noise=0.0,
                         start_yaw_noise=0.0, physics=broken)
    reference = DroneRacingEnv(track="straight-3", num_envs=3, seed=0,
                               start_position_noise=0.0, start_yaw_noise=0.0, physics=healthy)
    obs, _ = env.reset()
    ref, _ = reference.reset()
    obs, _, term, _, info = env.step(hover_actions(env))
    ref, *_ = reference.step(hover_actions(reference))
    assert term.tolist() == [False, True, False]
    assert info["crash_cause"][1] == "non_finite_state"
    np.testing.assert_array_equal(obs[[0, 2]], ref[[0, 2]])  # the others did not notice
    assert np.isfinite(obs).all()
    for _ in range(20):  # and fly on exactly like the healthy twin
        obs, _, term, _, info = env.step(hover_actions(env))
        ref, *_ = reference.step(hover_actions(reference))
        np.testing.assert_array_equal(obs[[0, 2]], ref[[0, 2]])


def test_episode_shorter_than_a_control_period_is_rejected():
    with pytest.raises(IcarusUserError, match="shorter than one control period"):
        icarus.make_env("mujoco", episode_time=0.001)


def test_masked_reset_needs_a_full_reset_first():
    env = icarus.make_env("mujoco", num_envs=2)
    with pytest.raises(RuntimeError, match="without reset_mask"):
        env.reset(options={"reset_mask": np.array([True, False])})
    env.reset()
    env.set_track("circle-3")
    with pytest.raises(RuntimeError, match="set_track"):
        env.reset(options={"reset_mask": np.array([True, False])})


class _OptionsBackend(MujocoPhysics):
    """A backend with settings of its own."""

    backend_name = "with-options"

    class Options(pydantic.BaseModel):
        model_config = pydantic.ConfigDict(extra="forbid")
        port: int = pydantic.Field(14550, ge=1, le=65535)

    options_model = Options


def test_backend_options_are_validated_by_the_backend():
    env = DroneRacingEnv(track="straight-3", backend_options={"port": 14560},
                         physics=_OptionsBackend)
    assert env.backend_options.port == 14560
    with pytest.raises(IcarusUserError, match=r"backend_options: invalid: port"):
        DroneRacingEnv(track="straight-3", backend_options={"port": 0},
                       physics=_OptionsBackend)
    with pytest.raises(IcarusUserError, match="takes no backend_options"):
        icarus.make_env("mujoco", backend_options={"port": 1})


def test_the_backend_gets_its_own_seeded_stream():
    a, b = (icarus.make_env("mujoco", seed=11) for _ in range(2))
    assert a.backend_seed == b.backend_seed
    assert a.backend_rng.random() == b.backend_rng.random()
    assert icarus.make_env("mujoco", seed=12).backend_seed != a.backend_seed


@pytest.mark.parametrize("native_hz, control_hz", [(240, 50), (500, 50), (1000, 30)])
def test_a_simulators_own_rate_is_kept_on_the_control_clock(native_hz, control_hz):
    """native_hz that does not divide the control rate: the steps per period alternate and
    the simulator never drifts a whole step from the control clock."""
    env = icarus.make_env("mujoco", "straight-3", num_envs=1, control_hz=control_hz,
                          physics_hz=control_hz * 10)
    env.physics.native_hz = native_hz
    counts = np.array([env.physics.native_steps() for _ in range(3 * control_hz)])
    assert counts.sum() == 3 * native_hz
    assert set(counts) <= {native_hz // control_hz, -(-native_hz // control_hz)}
    elapsed = np.cumsum(counts) / native_hz
    clock = np.arange(1, counts.size + 1) / control_hz
    assert np.abs(elapsed - clock).max() < 1.0 / native_hz
