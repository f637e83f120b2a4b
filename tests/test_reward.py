"""RewardShaper: named components, weights, potential-based progress, normalization."""

import numpy as np
import pytest

import icarus
from icarus.policies.scripted import ScriptedPilot
from icarus.reward import COMPONENTS, RewardConfig, RewardShaper, RunningStd
from icarus.tracks import Gate, Track

ONE_GATE = Track(name="one", gates=[Gate(position=(4.0, 0.0, 1.5))], start_position=(0, 0, 1.5),
                 arena_min=(-5, -5, 0), arena_max=(8, 5, 4))


def random_inputs(rng, n=8):
    return dict(
        potential_before=rng.normal(size=n),
        potential_after=rng.normal(size=n),
        passed=rng.random(n) < 0.3,
        crashed=rng.random(n) < 0.2,
        completed=rng.random(n) < 0.1,
        velocity=rng.normal(size=(n, 3)),
        gate_normal=np.tile([1.0, 0, 0], (n, 1)),
        rpy=rng.normal(size=(n, 3)),
        angular_velocity=rng.normal(size=(n, 3)),
        dt=0.02,
        done=rng.random(n) < 0.2,
    )


@pytest.mark.parametrize("normalize", [False, True])
def test_components_add_up_to_the_total(normalize):
    rng = np.random.default_rng(0)
    shaper = RewardShaper(RewardConfig(normalize=normalize, alive=0.3), 8)
    for _ in range(20):
        total, parts = shaper.compute(**random_inputs(rng))
        assert set(parts) == set(COMPONENTS)
        np.testing.assert_allclose(sum(parts.values()), total, rtol=1e-12, atol=1e-12)


def test_weights_come_from_config():
    rng = np.random.default_rng(1)
    inputs = random_inputs(rng)
    base = RewardShaper(RewardConfig(), 8).compute(**inputs)[1]
    doubled = RewardShaper(RewardConfig(gate_pass=20.0, progress=0.0), 8).compute(**inputs)[1]
    np.testing.assert_allclose(doubled["gate_pass"], 2 * base["gate_pass"])
    assert not doubled["progress"].any()


def test_negative_weight_is_rejected():
    with pytest.raises(ValueError, match="greater than or equal to 0"):
        RewardConfig(crash=-1.0)


def fly(env, policy, steps):
    obs, _ = env.reset(seed=0)
    totals = {k: 0.0 for k in COMPONENTS}
    ret = 0.0
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(policy(obs))
        ret += float(reward[0])
        for k, v in info["reward_components"].items():
            totals[k] += float(v[0])
        if term[0] or trunc[0]:
            break
    return ret, totals


def hover_policy(env):
    def act(obs):
        a = np.zeros((1, 4), np.float32)
        a[:, 0] = env.drone.hover_action
        return a
    return act


def quiet(track):
    return icarus.make_env("mujoco", track, num_envs=1, seed=0, start_position_noise=0.0,
                           start_yaw_noise=0.0)


def test_progress_of_every_step_is_the_potential_difference_rebased_at_passages():
    """The shaper inside the env: each step's progress is phi(p_t) - phi(p_t-1) toward the
    target held during the step, and after a passage the next step counts toward the new
    gate (no jump from the target switch)."""
    env = quiet("straight-3")
    pilot = ScriptedPilot(env.drone)
    obs, _ = env.reset(seed=0)
    centers = env.track_batch.centers[0]
    before = env.physics_state().position[0].copy()
    target = 0
    checked, passages = 0, 0
    for _ in range(500):
        obs, _, term, trunc, info = env.step(pilot(obs))
        if term[0] or trunc[0]:
            break
        after = env.physics_state().position[0].copy()
        expected = (np.linalg.norm(before - centers[target])
                    - np.linalg.norm(after - centers[target]))
        assert info["reward_components"]["progress"][0] == pytest.approx(expected, abs=1e-9)
        passages += int(info["passed_gate"][0])
        target = int(info["target_gate"][0])
        before = after
        checked += 1
    assert passages == 2 and checked > 50  # two passages inside the checked steps


def test_axis_progress_mode_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="beside a gate"):
        RewardConfig(progress_mode="axis")


def test_hovering_in_front_of_a_gate_earns_no_progress():
    env = quiet(ONE_GATE)
    _, parts = fly(env, hover_policy(env), 100)
    assert parts["progress"] == pytest.approx(0.0, abs=1e-9)
    assert parts["gate_pass"] == 0.0


def test_flying_through_the_gate_earns_more_than_hovering_before_it():
    env = quiet(ONE_GATE)
    hovered, _ = fly(env, hover_policy(env), 150)
    env = quiet(ONE_GATE)
    flown, parts = fly(env, ScriptedPilot(env.drone), 150)
    assert parts["gate_pass"] > 0 and parts["completion"] > 0
    assert parts["progress"] > 3.0  # about the 4 m to the gate centre
    assert flown > hovered + 10.0


def test_running_std_matches_numpy():
    rng = np.random.default_rng(2)
    data = rng.normal(3.0, 2.0, size=1000)
    stats = RunningStd()
    for chunk in np.array_split(data, 37):
        stats.update(chunk)
    assert stats.mean == pytest.approx(data.mean())
    assert stats.std == pytest.approx(data.std())


def test_the_perception_reward_pays_for_the_target_gate_near_the_camera_axis():
    """-w (1 - exp(-(angle / scale)^4)) per second: a drone facing the gate pays little (the
    gate is 20 degrees below the tilted axis), one turned away the whole weight; off by
    default."""
    def track(yaw):
        return Track(gates=[Gate(position=(10.0, 0.0, 1.5))], start_position=(0.0, 0.0, 1.5),
                     start_yaw=yaw, arena_min=(-20, -20, 0), arena_max=(20, 20, 6))

    hover = np.zeros((2, 4), dtype=np.float32)
    kw = dict(num_envs=2, seed=0, start_position_noise=0.0, start_yaw_noise=0.0)
    # env 1 starts turned round: the gate behind it
    env = icarus.make_env("mujoco", [track(0.0), track(np.pi)], reward={"perception": 2.0},
                          **kw)
    env.reset(seed=0)
    hover[:, 0] = 2 * 9.81 / env.drone.max_collective_accel - 1
    info = env.step(hover)[4]
    got = info["reward_components"]["perception"]
    want = -2.0 * env.control_dt * (1 - np.exp(-(20.0 / 30.0) ** 4))
    assert got[0] == pytest.approx(want, rel=0.03)
    assert got[1] == pytest.approx(-2.0 * env.control_dt, rel=1e-6)
    plain = icarus.make_env("mujoco", track(0.0), **kw)
    plain.reset(seed=0)
    assert not plain.step(hover)[4]["reward_components"]["perception"].any()


def test_the_overspeed_cost_charges_each_m_s_above_the_limit_while_flying():
    n = 4
    inputs = random_inputs(np.random.default_rng(1), n)
    inputs["velocity"] = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 12.0], [6.0, 8.0, 0.0],
                                   [0.0, 9.0, 0.0]])  # speeds 5, 12, 10, 9 m/s
    inputs["crashed"] = np.array([False, False, False, True])
    off = RewardShaper(RewardConfig(), n).compute(**inputs)[1]["overspeed"]
    assert not off.any()  # off by default
    got = RewardShaper(RewardConfig(overspeed=3.0, speed_limit=8.0), n).compute(
        **inputs)[1]["overspeed"]
    # below the limit nothing; above it 3 per m/s over per second; a crashed drone nothing
    np.testing.assert_allclose(got, [0.0, -3.0 * 4.0 * 0.02, -3.0 * 2.0 * 0.02, 0.0])


def test_the_overspeed_cost_reaches_the_env_and_stays_off_a_slow_flight():
    kw = dict(num_envs=2, seed=0, start_position_noise=0.0, start_yaw_noise=0.0)
    slow = icarus.make_env("mujoco", "straight-3", reward={"overspeed": 1.0}, **kw)
    tight = icarus.make_env("mujoco", "straight-3",
                            reward={"overspeed": 1.0, "speed_limit": 0.5}, **kw)
    for env in (slow, tight):
        obs, _ = env.reset(seed=0)
    pilot = ScriptedPilot(slow.drone)
    costs = {"slow": 0.0, "tight": 0.0}
    for _ in range(100):
        action = pilot(obs)
        costs["slow"] += slow.step(action)[4]["reward_components"]["overspeed"].sum()
        obs, _, _, _, info = tight.step(action)
        costs["tight"] += info["reward_components"]["overspeed"].sum()
    assert costs["slow"] == 0.0 and costs["tight"] < -0.5


def test_two_reward_normalizations_at_once_are_refused_naming_both_keys(tmp_path):
    """The env's running-std scaling and VecNormalize's return scaling would both divide
    the reward; a config that turns on both is a one-line error naming both keys."""
    from icarus.config import load_run_config
    from icarus.errors import IcarusUserError
    from icarus.training import load_resume_config

    both = tmp_path / "both.toml"
    both.write_text("[env.reward]\nnormalize = true\n\n[train]\nnormalize_reward = true\n")
    with pytest.raises(IcarusUserError) as info:
        load_run_config(both)
    message = str(info.value)
    assert "\n" not in message and str(both) in message
    assert "[env.reward] normalize" in message and "[train] normalize_reward" in message
    assert "set the other to false" in message
    one = tmp_path / "one.toml"
    one.write_text("[env.reward]\nnormalize = true\n")
    assert load_run_config(one).env.reward.normalize
    # a resume whose overlay turns on the second one is refused the same way
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(load_run_config(
        None, normalize_reward=True).to_toml())
    overlay = tmp_path / "overlay.toml"
    overlay.write_text("[env.reward]\nnormalize = true\n")
    with pytest.raises(IcarusUserError, match=r"\[train\] normalize_reward = true both"):
        load_resume_config(run, overlay)
