"""Does splitting the drones over two worker processes beat one process? (issue 5)

Measures, on this machine, (1) stepping alone: one batched env of 256 drones
versus ``SplitEnv`` with two workers of 128, and (2) SB3 PPO end to end with
the training defaults on each. Prints a JSON line per figure.

    python benchmarks/two_process.py [--repeats 3]

``SplitEnv`` lives here and not in the package: it looks like a
``DroneRacingEnv`` to its callers but runs ``workers`` batched envs in their
own processes, actions/observations/rewards/flags in shared memory and the
small ``info`` dicts through pipes. On the 2-core development machine it
loses (docs/results.md, "Both cores"), so ICARUS does not offer it as an option.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import statistics
import time
from multiprocessing import shared_memory
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from icarus.env import EnvConfig
from icarus.errors import IcarusUserError
from icarus.observation import OBS_DIM
from icarus.tracks import Track, TrackBatch, get_track

SEED_STRIDE = 1_000_003


def _shares(num_envs: int, workers: int) -> list[int]:
    base, extra = divmod(num_envs, workers)
    return [base + (k < extra) for k in range(workers)]


class _SharedArrays:
    """Named numpy arrays over one shared-memory block."""

    LAYOUT = (("actions", 4, np.float32), ("obs", OBS_DIM, np.float32),
              ("reward", 0, np.float32), ("terminated", 0, np.bool_),
              ("truncated", 0, np.bool_))

    def __init__(self, num_envs: int, name: str | None = None):
        sizes = [num_envs * max(width, 1) * np.dtype(dt).itemsize for _, width, dt in self.LAYOUT]
        create = name is None
        self.shm = shared_memory.SharedMemory(name=name, create=create, size=sum(sizes))
        self.arrays: dict[str, np.ndarray] = {}
        offset = 0
        for (key, width, dtype), size in zip(self.LAYOUT, sizes, strict=True):
            shape = (num_envs, width) if width else (num_envs,)
            self.arrays[key] = np.ndarray(shape, dtype=dtype, buffer=self.shm.buf, offset=offset)
            offset += size

    def close(self, unlink: bool = False) -> None:
        self.arrays.clear()
        self.shm.close()
        if unlink:
            self.shm.unlink()


def _worker(conn, shm_name: str, num_envs: int, lo: int, hi: int, backend: str, track: Track,
            seed: int | None, config: dict[str, Any]) -> None:
    from icarus import make_env

    shared = _SharedArrays(num_envs, shm_name)
    a = shared.arrays
    env = make_env(backend, track, num_envs=hi - lo, seed=seed, config=config)
    try:
        while True:
            cmd, arg = conn.recv()
            if cmd == "step":
                obs, reward, term, trunc, info = env.step(a["actions"][lo:hi])
                a["obs"][lo:hi] = obs
                a["reward"][lo:hi] = reward
                a["terminated"][lo:hi] = term
                a["truncated"][lo:hi] = trunc
                conn.send(info)
            elif cmd == "reset":
                obs, _ = env.reset(seed=arg["seed"], options=arg["options"])
                a["obs"][lo:hi] = obs
                conn.send(None)
            elif cmd == "set_track":
                env.set_track(arg)
                conn.send(None)
            elif cmd == "close":
                break
    except Exception as exc:  # report to the parent instead of dying silently
        conn.send(exc)
    finally:
        env.close()
        shared.close()
        conn.close()


def _merge_infos(infos: list[dict[str, Any]], shares: list[int]) -> dict[str, Any]:
    merged: dict[str, Any] = {}
    n = sum(shares)
    for key in infos[0]:
        if key in ("final_obs", "_final_obs"):
            continue
        if key == "reward_components":
            merged[key] = {k: np.concatenate([i[key][k] for i in infos]) for k in infos[0][key]}
        else:
            merged[key] = np.concatenate([i[key] for i in infos])
    if any("final_obs" in i for i in infos):
        final = np.zeros((n, OBS_DIM), dtype=np.float32)
        mask = np.zeros(n, dtype=bool)
        start = 0
        for info, share in zip(infos, shares, strict=True):
            if "final_obs" in info:
                final[start:start + share] = info["final_obs"]
                mask[start:start + share] = info["_final_obs"]
            start += share
        merged["final_obs"], merged["_final_obs"] = final, mask
    return merged


class SplitEnv:
    """``num_envs`` drones of ``backend`` in ``workers`` processes; DroneRacingEnv's API."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, backend: str, track: str | Track = "straight-3", num_envs: int = 2,
                 seed: int | None = None, config: EnvConfig | dict | None = None,
                 workers: int = 2, **overrides: Any):
        from icarus.drone import get_preset
        from icarus.registry import get_backend

        get_backend(backend)
        if not 1 <= workers <= num_envs:
            raise IcarusUserError(f"workers must be 1..num_envs ({num_envs}), got {workers}")
        self.config = EnvConfig.build(config, **overrides)
        self.track = get_track(track)
        self.num_envs = num_envs
        self.track_batch = TrackBatch.from_tracks([self.track] * self.num_envs)
        self.drone = get_preset(self.config.drone)
        self.control_dt = 1.0 / self.config.control_hz
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._shares = _shares(num_envs, workers)
        self._shared = _SharedArrays(num_envs)
        ctx = mp.get_context("spawn")
        self._conns, self._procs = [], []
        start = 0
        for k, share in enumerate(self._shares):
            parent, child = ctx.Pipe()
            worker_seed = None if seed is None else seed + k * SEED_STRIDE
            proc = ctx.Process(
                target=_worker, daemon=True,
                args=(child, self._shared.shm.name, num_envs, start, start + share, backend,
                      self.track, worker_seed, self.config.model_dump()),
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
            start += share

    def _call(self, cmd: str, args: list[Any]) -> list[Any]:
        for conn, arg in zip(self._conns, args, strict=True):
            conn.send((cmd, arg))
        replies = [conn.recv() for conn in self._conns]
        for reply in replies:
            if isinstance(reply, Exception):
                raise reply
        return replies

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        mask = None if options is None else options.get("reset_mask")
        args, start = [], 0
        for k, share in enumerate(self._shares):
            sub = None if mask is None else {"reset_mask": np.asarray(mask)[start:start + share]}
            args.append({"seed": None if seed is None else seed + k * SEED_STRIDE,
                         "options": sub})
            start += share
        self._call("reset", args)
        return self._shared.arrays["obs"].copy(), {}

    def step(self, actions: np.ndarray):
        a = self._shared.arrays
        actions = np.asarray(actions, dtype=np.float32)
        if actions.shape != (self.num_envs, 4):
            raise IcarusUserError(
                f"actions have shape {actions.shape}, expected ({self.num_envs}, 4)"
            )
        a["actions"][:] = actions
        infos = self._call("step", [None] * len(self._conns))
        return (a["obs"].copy(), a["reward"].copy(), a["terminated"].copy(),
                a["truncated"].copy(), _merge_infos(infos, self._shares))

    def set_track(self, track: str | Track) -> None:
        self.track = get_track(track)
        self.track_batch = TrackBatch.from_tracks([self.track] * self.num_envs)
        self._call("set_track", [self.track] * len(self._conns))

    def close(self) -> None:
        if not self._procs:
            return
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()
        self._procs = []
        self._shared.close(unlink=True)

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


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
    from icarus.policies.sb3.ppo import build_ppo
    from icarus.policies.sb3.vecenv import RaceVecEnv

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
