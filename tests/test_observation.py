"""The 39-D observation means what the table says."""

import math

import numpy as np
import pytest

import icarus
from icarus.observation import OBS_DESCRIPTION, OBS_DIM, OBS_LAYOUT
from icarus.tracks import Gate, Track

L = OBS_LAYOUT


def test_layout_covers_every_index_once():
    covered = np.zeros(OBS_DIM, dtype=int)
    for s in L.values():
        covered[s] += 1
    assert covered.tolist() == [1] * OBS_DIM
    assert set(OBS_DESCRIPTION) == set(L)


def gate_ahead_track(distance=3.0):
    return Track(
        name="ahead", gates=[Gate(position=(distance, 0.0, 1.5))], start_position=(0, 0, 1.5),
        arena_min=(-5, -5, 0), arena_max=(8, 5, 4),
    )


def quiet_env(track, **kw):
    return icarus.make_env("mujoco", track, num_envs=1, seed=0, start_position_noise=0.0,
                           start_yaw_noise=0.0, **kw)


def hover(env, yaw_rate=0.0):
    a = np.zeros((1, 4), np.float32)
    a[:, 0] = env.drone.hover_action
    a[:, 3] = yaw_rate
    return a


def test_gate_three_metres_ahead_reads_3_0_0():
    env = quiet_env(gate_ahead_track())
    obs, _ = env.reset()
    np.testing.assert_allclose(obs[0, L["gate0_rel_position"]], [3.0, 0.0, 0.0], atol=1e-6)
    # single-gate track: the lookahead slots past the last gate repeat it
    np.testing.assert_allclose(obs[0, L["gate2_rel_position"]], [3.0, 0.0, 0.0], atol=1e-6)


def test_after_yawing_90_deg_left_the_gate_reads_0_minus3_0():
    env = quiet_env(gate_ahead_track())
    obs, _ = env.reset()
    for _ in range(100):
        if obs[0, L["rpy"]][2] >= math.pi / 2 - 0.05:
            break
        obs, *_ = env.step(hover(env, yaw_rate=0.3))
    for _ in range(10):  # let the yaw rate settle to zero
        obs, *_ = env.step(hover(env))
    assert obs[0, L["rpy"]][2] == pytest.approx(math.pi / 2, abs=0.15)
    rel = obs[0, L["gate0_rel_position"]]
    np.testing.assert_allclose(rel, [0.0, -3.0, 0.0], atol=0.25)


def test_imu_reads_plus_g_hovering_and_zero_in_free_fall():
    env = quiet_env(gate_ahead_track())
    obs, _ = env.reset()
    for _ in range(25):
        obs, *_ = env.step(hover(env))
    np.testing.assert_allclose(obs[0, L["imu_specific_force"]], [0, 0, 9.81], atol=0.05)
    fall = hover(env)
    fall[:, 0] = -1.0
    for _ in range(10):
        obs, *_ = env.step(fall)
    np.testing.assert_allclose(obs[0, L["imu_specific_force"]], [0, 0, 0], atol=0.05)
    assert obs[0, L["velocity"]][2] < -1.5  # it is really falling


def test_relative_velocity_is_minus_drone_velocity_in_body_frame():
    env = quiet_env(gate_ahead_track())
    obs, _ = env.reset()
    fall = hover(env)
    fall[:, 0] = -1.0
    for _ in range(5):
        obs, *_ = env.step(fall)
    vz = obs[0, L["velocity"]][2]
    np.testing.assert_allclose(obs[0, L["gate0_rel_velocity"]], [0, 0, -vz], atol=1e-4)


def test_metadata_progress_time_and_target_fraction():
    from icarus.policies.scripted import ScriptedPilot

    env = quiet_env("straight-3")
    pilot = ScriptedPilot(env.drone)
    obs, _ = env.reset()
    assert obs[0, 36:39].tolist() == [0.0, 0.0, 0.0]
    seen = set()
    for _ in range(400):
        obs, _, term, trunc, info = env.step(pilot(obs))
        if term[0] or trunc[0]:
            break
        seen.add(round(float(obs[0, L["course_progress"]][0]), 3))
        assert obs[0, L["target_gate_fraction"]][0] == pytest.approx(
            info["target_gate"][0] / 3)
    assert {0.0, 0.333, 0.667} <= seen
    assert 0.0 < info["final_obs"][0, L["time_fraction"]][0] < 1.0
    assert info["final_obs"][0, L["course_progress"]][0] == pytest.approx(1.0)


def test_imu_noise_has_its_own_random_stream():
    """Turning IMU noise on leaves the start poses of a seed unchanged (and the noise is
    reproducible per seed)."""
    import icarus

    def starts(**overrides):
        env = icarus.make_env("mujoco", "circle-8", num_envs=8, seed=3, random_start_gate=True,
                              start_position_noise=0.3, episode_time=0.1, **overrides)
        obs, _ = env.reset(seed=3)
        for _ in range(12):  # 5-step episodes end and restart: the autoreset draws starts
            obs, *_ = env.step(np.tile([-1.0, 0, 0, 0], (8, 1)))
        state = env.physics_state()
        env.close()
        return state.position, obs

    quiet_pos, quiet_obs = starts()
    noisy_pos, noisy_obs = starts(imu_accel_noise=0.5, imu_gyro_noise=0.1)
    np.testing.assert_array_equal(quiet_pos, noisy_pos)
    imu = OBS_LAYOUT["imu_specific_force"]
    assert not np.array_equal(quiet_obs[:, imu], noisy_obs[:, imu])
    again_pos, again_obs = starts(imu_accel_noise=0.5, imu_gyro_noise=0.1)
    np.testing.assert_array_equal(noisy_obs, again_obs)
