"""SplitEnv: the drones of one batch in two worker processes, same API and semantics."""

import numpy as np

from icarus.parallel import SplitEnv, _merge_infos
from icarus.policies.scripted import ScriptedPilot


def test_split_env_flies_and_autoresets():
    env = SplitEnv("mujoco", "straight-3", num_envs=5, seed=0, workers=2, episode_time=4.0)
    try:
        obs, _ = env.reset(seed=0)
        assert obs.shape == (5, 39)
        pilot = ScriptedPilot(env.drone)
        successes = np.zeros(5, dtype=bool)
        for _ in range(250):
            obs, reward, term, trunc, info = env.step(pilot(obs))
            assert reward.shape == (5,) and info["gates_passed"].shape == (5,)
            successes |= info["success"]
            if term.any():
                assert info["_final_obs"][term].all()
                assert np.isfinite(info["final_obs"][term]).all()
        assert successes.all()
        env.set_track("circle-3")
        obs, _ = env.reset(seed=1)
        assert env.track.name == "circle-3" and obs.shape == (5, 39)
    finally:
        env.close()


def test_merge_infos_places_final_obs_of_each_worker():
    a = {"gates_passed": np.array([1, 2]), "reward_components": {"time": np.zeros(2)}}
    b = {"gates_passed": np.array([3]), "reward_components": {"time": np.ones(1)},
         "final_obs": np.full((1, 39), 7.0), "_final_obs": np.array([True])}
    merged = _merge_infos([a, b], [2, 1])
    assert merged["gates_passed"].tolist() == [1, 2, 3]
    assert merged["reward_components"]["time"].tolist() == [0, 0, 1]
    assert merged["_final_obs"].tolist() == [False, False, True]
    assert merged["final_obs"][2, 0] == 7.0 and merged["final_obs"][0, 0] == 0.0
