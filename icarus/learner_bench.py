"""The ``learner`` section of ``icarus bench``: PPO end to end with the default learner,
against SB3 PPO with the defaults of commit 7e78d94, and on an env that costs nothing.

All three train in one process, alternated repeat by repeat (a change of load on the
machine hits every one): ``env_steps_per_s`` is the default learner (``TrainConfig()``)
on the MuJoCo circle-8 env with random start gates, ``baseline_env_steps_per_s`` SB3's
PPO as ICARUS trained by default at 7e78d94 (256 drones x 64 steps, batch 4,096, 5
epochs, [256, 256] tanh, 1 torch thread, float32), ``null_env_steps_per_s`` the default
learner on ``NullVecEnv`` (same spaces, no physics). ``env_time_share`` is the env's
share of an iteration of the default learner: 1 - (time on the null env / time on the
real env). Every run has ``VecNormalize`` on observations, as training does.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from .observation import OBS_DIM


class NullVecEnv(VecEnv):
    """An SB3 VecEnv with the racing spaces whose step costs nothing."""

    def __init__(self, num_envs: int) -> None:
        obs_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        super().__init__(num_envs, obs_space, act_space)
        self._obs = np.zeros((num_envs, OBS_DIM), np.float32)
        self._reward = np.zeros(num_envs, np.float32)
        self._done = np.zeros(num_envs, bool)
        self._infos = [{} for _ in range(num_envs)]

    def reset(self):
        return self._obs

    def step_async(self, actions):
        pass

    def step_wait(self):
        return self._obs, self._reward, self._done, self._infos

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [None] * self.num_envs

    def set_attr(self, attr_name, value, indices=None):
        pass

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [None] * self.num_envs

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * self.num_envs


#: SB3's PPO as the default training ran it at commit 7e78d94
BASELINE = {"learner": "sb3", "torch_threads": 1, "precision": "float32",
            "net_arch": [256, 256], "n_epochs": 5, "batch_size": 4096, "n_steps": 64}


def bench_learner(backend: str = "mujoco", repeats: int = 3, rollouts: int = 2) -> dict[str, Any]:
    """The three rates (median of ``repeats``, each ``rollouts`` PPO iterations)."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from . import make_env
    from .config import TrainConfig
    from .policies.learners import build_model
    from .policies.sb3.vecenv import RaceVecEnv
    from .training.threads import apply_thread_policy

    default = TrainConfig()
    baseline = TrainConfig(**BASELINE)
    apply_thread_policy(default, default.learner)  # XLA's flags, before JAX starts
    steps = default.n_steps * default.num_envs * rollouts

    def race_env():
        return RaceVecEnv(make_env(backend, "circle-8", num_envs=default.num_envs, seed=0,
                                   random_start_gate=True))

    def threads(train: TrainConfig) -> None:
        if train.learner == "sb3":
            torch.set_num_threads(train.torch_threads or torch.get_num_threads())

    def build(env, train: TrainConfig):
        threads(train)
        model = build_model(VecNormalize(env, norm_obs=True, norm_reward=False), train)
        # warm-up: XLA compiles the acting network and the update on the first rollouts
        # (the overlapped update's parameters come back committed to another device)
        for _ in range(2):
            model.learn(train.n_steps * train.num_envs, reset_num_timesteps=False)
        return model, train

    models = {"default": build(race_env(), default), "baseline": build(race_env(), baseline),
              "null": build(NullVecEnv(default.num_envs), default)}
    rates: dict[str, list[float]] = {key: [] for key in models}
    for _ in range(repeats):
        for key, (model, train) in models.items():
            threads(train)
            start = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            rates[key].append(steps / (time.perf_counter() - start))
    for model, _ in models.values():
        model.get_env().close()
    rate = {key: statistics.median(values) for key, values in rates.items()}
    return {
        "backend": backend,
        "learner": default.learner,
        "net_arch": list(default.net_arch),
        "n_epochs": default.n_epochs,
        "overlap_update": default.overlap_update,
        "num_envs": default.num_envs,
        "n_steps": default.n_steps,
        "batch_size": default.batch_size,
        "env_steps_per_s": rate["default"],
        "baseline": dict(BASELINE, commit="7e78d94"),
        "baseline_env_steps_per_s": rate["baseline"],
        "speedup": rate["default"] / rate["baseline"],
        "null_env_steps_per_s": rate["null"],
        "env_time_share": 1.0 - rate["default"] / rate["null"],
        "repeats": {key: values for key, values in rates.items()},
    }
