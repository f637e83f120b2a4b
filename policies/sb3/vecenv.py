"""``RaceVecEnv``: one batched ``DroneRacingEnv`` presented to stable-baselines3 as a ``VecEnv``.

The env is a gymnasium ``VectorEnv`` with SAME_STEP autoreset. The two vector
APIs differ (SB3 wants ``dones`` and a list of per-env info dicts with
``terminal_observation``; gymnasium gives ``terminated``/``truncated`` and a
dict of arrays), so one must never be passed as the other.

At the end of each episode the per-env info holds, besides SB3's keys
(``terminal_observation``, ``TimeLimit.truncated``, ``episode`` = {r, l, t},
``is_success``), the race statistics: ``gates_passed``, ``success``,
``crash_cause``, ``lap_time``, ``speed`` (mean speed at its gate passages,
m/s, None without passage), ``reward_components`` (the episode's sum of
each reward component) and, with domain randomization, ``randomization`` (the
episode's draws, field -> list). Callbacks read these; they never reach into
the env.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from icarus.env import DroneRacingEnv
from icarus.reward import COMPONENTS
from icarus.tracks import Track

#: Raw actions an adapter with an action-bound cost takes (SB3 clips samples to its space).
RAW_ACTION_BOUND = 10.0
#: The name under which the action-bound cost is logged (``reward/action_bound``).
ACTION_BOUND = "action_bound"


def bound_actions(raw: np.ndarray, cost: float) -> tuple[np.ndarray, np.ndarray]:
    """(actions clipped to [-1, 1], (N,) reward ``-cost * sum(max(0, |raw| - 1)^2)``)."""
    raw = np.asarray(raw, dtype=np.float64)
    excess = np.maximum(np.abs(raw) - 1.0, 0.0)
    return np.clip(raw, -1.0, 1.0).astype(np.float32), -cost * np.sum(excess**2, axis=1)


class RaceVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one batched ``DroneRacingEnv`` (all drones step together)."""

    def __init__(self, env: DroneRacingEnv, privileged: bool = False,
                 action_bound_cost: float = 0.0):
        """``privileged``: each observation row is the env's observation followed by its
        ``privileged_observation`` (an asymmetric critic reads both, the actor only the
        first ``env.obs_dim`` values). ``action_bound_cost`` > 0: the adapter takes raw
        actions in [-RAW_ACTION_BOUND, RAW_ACTION_BOUND] (so SB3 passes the policy's
        samples through instead of clipping them to [-1, 1]), flies them clipped to the
        env's [-1, 1] and adds ``-c * sum(max(0, |a| - 1)^2)`` to the reward, logged as the
        ``action_bound`` component (``[train] action_bound_cost``)."""
        self.env = env
        self.privileged = privileged
        self.action_bound_cost = float(action_bound_cost)
        env.emit_privileged = privileged
        self._actions: np.ndarray | None = None
        n = env.num_envs
        self._episode_return = np.zeros(n)
        self._episode_length = np.zeros(n, dtype=np.int64)
        self._components = {name: np.zeros(n) for name in COMPONENTS}
        self._t0 = time.time()
        space = env.single_observation_space
        if privileged:
            import gymnasium as gym

            space = gym.spaces.Box(-np.inf, np.inf, (env.obs_dim + env.privileged_dim,),
                                   np.float32)
        action_space = env.single_action_space
        if self.action_bound_cost > 0:
            import gymnasium as gym

            action_space = gym.spaces.Box(-RAW_ACTION_BOUND, RAW_ACTION_BOUND,
                                          action_space.shape, np.float32)
            self._components[ACTION_BOUND] = np.zeros(n)
        super().__init__(n, space, action_space)

    def _with_privileged(self, obs: np.ndarray, privileged: np.ndarray | None = None):
        if not self.privileged:
            return obs
        extra = self.env.privileged_observation() if privileged is None else privileged
        return np.concatenate([obs, extra], axis=1)

    # --- the racing-specific method the curriculum calls --------------------------------

    def set_track(self, track: str | Track) -> None:
        """Fly ``track`` from now on; call ``reset`` next (episodes in flight are dropped)."""
        self.env.set_track(track)

    def track_name(self) -> str:
        """Name of the track being flown (or of the track source: 'generated (...)')."""
        return self.env.track_source.name

    def set_level_weights(self, weights: list[float]) -> None:
        """Difficulty-level probabilities of a generated-track source (the track curriculum)."""
        self.env.track_source.set_level_weights(weights)

    def track_replay_state(self) -> list[list[int]] | None:
        """A generated-track source's failed-track replay buffer (None for other sources)."""
        source = self.env.track_source
        return ([list(key) for key in source.failed_tracks] if hasattr(source, "failed_tracks")
                else None)

    def load_track_replay(self, state: list[list[int]]) -> None:
        """Restore ``track_replay_state`` (a resumed run; a source without replay has
        nothing to restore)."""
        source = self.env.track_source
        if hasattr(source, "load_replay_state"):
            source.load_replay_state(state)

    # --- VecEnv -------------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, _ = self.env.reset(seed=seed)
        obs = self._with_privileged(obs)
        self._reset_seeds()
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        for acc in self._components.values():
            acc[:] = 0.0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        actions, bound_cost = self._actions, None
        if self.action_bound_cost > 0:
            actions, bound_cost = bound_actions(actions, self.action_bound_cost)
        obs, reward, terminated, truncated, info = self.env.step(actions)
        if bound_cost is not None:
            reward = reward + bound_cost
            info["reward_components"] = {**info["reward_components"],
                                         ACTION_BOUND: bound_cost}
        dones = terminated | truncated
        obs = self._with_privileged(obs)
        final = (self._with_privileged(info["final_obs"], info.get("final_privileged"))
                 if dones.any() else None)
        self._episode_return += reward
        self._episode_length += 1
        for name, value in info["reward_components"].items():
            self._components[name] += value
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            now = round(time.time() - self._t0, 6)
            speed_sum = info["speed_at_gates_sum"]
            for i in np.flatnonzero(dones):
                gates = int(info["gates_passed"][i])
                lap = float(info["lap_time"][i])
                infos[i] = {
                    "terminal_observation": final[i],
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "episode": {
                        "r": float(self._episode_return[i]),
                        "l": int(self._episode_length[i]),
                        "t": now,
                    },
                    "is_success": bool(info["success"][i]),
                    "gates_passed": gates,
                    "success": bool(info["success"][i]),
                    "crash_cause": str(info["crash_cause"][i]),
                    "lap_time": None if np.isnan(lap) else lap,
                    "speed": float(speed_sum[i]) / gates if gates > 0 else None,
                    "reward_components": {
                        name: float(acc[i]) for name, acc in self._components.items()
                    },
                }
                if "track_id" in info:  # a track per env: which one, at which level
                    infos[i]["track_id"] = int(info["track_id"][i])
                    infos[i]["track_level"] = int(info["track_level"][i])
                    infos[i]["track_replay"] = bool(info["track_replay"][i])
                if "randomization" in info:  # the finished episode's drone and sensor draws
                    infos[i]["randomization"] = {
                        name: value[i].tolist() for name, value in info["randomization"].items()
                    }
            self._episode_return[dones] = 0.0
            self._episode_length[dones] = 0
            for acc in self._components.values():
                acc[dones] = 0.0
        return obs, reward, dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        count = len(list(self._get_indices(indices)))
        if attr_name == "render_mode":
            return [None] * count
        return [getattr(self.env, attr_name)] * count

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(
            f"RaceVecEnv: drones share one env, so {attr_name!r} cannot be set per env"
        )

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        """Call a method of this adapter (e.g. ``set_track``) once; one result per env."""
        count = len(list(self._get_indices(indices)))
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result] * count

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
