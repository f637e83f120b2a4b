"""Does splitting the drones over two worker processes beat one process? (issue 5)

Measures, on this machine, (1) stepping alone: one batched env of 256 drones
versus ``SplitEnv`` with two workers of 128, and (2) SB3 PPO end to end with
the training defaults on each. Prints a JSON line per figure.

    python benchmarks/two_process.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def stepping(make, num_envs: int, steps: int, repeats: int) -> float:
    env = make()
    env.reset(seed=0)
    actions = np.tile([env.drone.hover_action, 0, 0, 0], (num_envs, 1)).astype(np.float32)
    for _ in range(20):
        env.step(actions)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        rates.append(steps * num_envs / (time.perf_counter() - start))
    env.close()
    return statistics.median(rates)


def ppo(make, repeats: int) -> float:
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from icarus.config import TrainConfig
    from icarus.policies.sb3 import RaceVecEnv, build_ppo

    train = TrainConfig()
    torch.set_num_threads(train.torch_threads or torch.get_num_threads())
    venv = VecNormalize(RaceVecEnv(make()), norm_obs=True, norm_reward=False)
    model = build_ppo(venv, train)
    rollout = train.n_steps * train.num_envs
    model.learn(rollout)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.learn(2 * rollout, reset_num_timesteps=False)
        rates.append(2 * rollout / (time.perf_counter() - start))
    venv.close()
    return statistics.median(rates)


def main() -> None:
    import icarus
    from icarus.parallel import SplitEnv

    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--num-envs", type=int, default=256)
    args = parser.parse_args()
    n = args.num_envs
    kinds = {
        "one_process": lambda: icarus.make_env("mujoco", "circle-8", num_envs=n, seed=0,
                                               random_start_gate=True),
        "two_workers": lambda: SplitEnv("mujoco", "circle-8", num_envs=n, seed=0, workers=2,
                                        random_start_gate=True),
    }
    for kind, make in kinds.items():
        rate = stepping(make, n, 100, args.repeats)
        print(json.dumps({"what": "stepping", "kind": kind, "num_envs": n,
                          "env_steps_per_s": round(rate)}), flush=True)
    for kind, make in kinds.items():
        rate = ppo(make, args.repeats)
        print(json.dumps({"what": "sb3_ppo", "kind": kind, "num_envs": n,
                          "env_steps_per_s": round(rate)}), flush=True)


if __name__ == "__main__":
    main()
