"""stable-baselines3 glue: a ``VecEnv`` adapter, the PPO builder, pilots for evaluation.

``RaceVecEnv`` presents one batched ``DroneRacingEnv`` (a gymnasium
``VectorEnv`` with SAME_STEP autoreset) to SB3 as a ``VecEnv``. The two vector
APIs differ (SB3 wants ``dones`` and a list of per-env info dicts with
``terminal_observation``; gymnasium gives ``terminated``/``truncated`` and a
dict of arrays), so one must never be passed as the other.

At the end of each episode the per-env info holds, besides SB3's keys
(``terminal_observation``, ``TimeLimit.truncated``, ``episode`` = {r, l, t},
``is_success``), the race statistics: ``gates_passed``, ``success``,
``crash_cause``, ``lap_time``, ``speed`` (mean speed at its gate passages,
m/s, None without passage) and ``reward_components`` (the episode's sum of
each reward component). Callbacks read these; they never reach into the env.

Pilots for evaluation: ``SB3Pilot`` (a saved PPO model plus its
``VecNormalize`` statistics) and ``NumpyPilot`` (an exported ``.npz`` of the
actor network and the observation statistics: small, torch-free, what the
package ships as ``--policy pretrained``).
"""

from __future__ import annotations

import json
import time
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from icarus.env import DroneRacingEnv
from icarus.errors import IcarusUserError
from icarus.reward import COMPONENTS
from icarus.track import Track


class RaceVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one batched ``DroneRacingEnv`` (all drones step together)."""

    def __init__(self, env: DroneRacingEnv):
        self.env = env
        self._actions: np.ndarray | None = None
        n = env.num_envs
        self._episode_return = np.zeros(n)
        self._episode_length = np.zeros(n, dtype=np.int64)
        self._components = {name: np.zeros(n) for name in COMPONENTS}
        self._t0 = time.time()
        super().__init__(n, env.single_observation_space, env.single_action_space)

    # --- the racing-specific method the curriculum calls --------------------------------

    def set_track(self, track: str | Track) -> None:
        """Fly ``track`` from now on; call ``reset`` next (episodes in flight are dropped)."""
        self.env.set_track(track)

    def track_name(self) -> str:
        """Name of the track being flown."""
        return self.env.track.name

    # --- VecEnv -------------------------------------------------------------------------

    def reset(self) -> np.ndarray:
        seed = self._seeds[0]
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0
        for acc in self._components.values():
            acc[:] = 0.0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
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
                    "terminal_observation": info["final_obs"][i],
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


class ScaledSchedule:
    """A learning-rate schedule times a factor the curriculum lowers at each promotion.

    SB3 recomputes the optimizer's rate from ``model.lr_schedule`` at every
    update, so this is where a decay must live. Picklable (no lambdas).
    """

    def __init__(self, initial: float, kind: str = "constant", factor: float = 1.0):
        self.initial = float(initial)
        self.kind = kind
        self.factor = float(factor)

    def __call__(self, progress_remaining: float) -> float:
        base = self.initial * (progress_remaining if self.kind == "linear" else 1.0)
        return base * self.factor

    def __repr__(self) -> str:
        return f"ScaledSchedule({self.initial}, {self.kind!r}, factor={self.factor})"


def install_schedule(model: Any, initial: float, kind: str, factor: float) -> ScaledSchedule:
    """Make ``model`` use ``ScaledSchedule`` (also after ``PPO.load``, which rebuilds it)."""
    schedule = ScaledSchedule(initial, kind, factor)
    model.learning_rate = schedule
    model.lr_schedule = schedule
    return schedule


def build_ppo(venv: Any, train: Any, tensorboard_log: str | None = None) -> Any:
    """PPO with an MLP policy ([256, 256] tanh by default) on CPU, from a ``TrainConfig``."""
    import torch
    from stable_baselines3 import PPO

    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[train.activation]
    schedule = ScaledSchedule(train.learning_rate, train.lr_schedule)
    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=schedule,
        n_steps=train.n_steps,
        batch_size=train.batch_size,
        n_epochs=train.n_epochs,
        gamma=train.gamma,
        gae_lambda=train.gae_lambda,
        clip_range=train.clip_range,
        ent_coef=train.ent_coef,
        vf_coef=train.vf_coef,
        max_grad_norm=train.max_grad_norm,
        target_kl=train.target_kl,
        policy_kwargs={
            "net_arch": {"pi": list(train.net_arch), "vf": list(train.net_arch)},
            "activation_fn": activation,
            "log_std_init": train.log_std_init,
        },
        tensorboard_log=tensorboard_log,
        seed=train.seed,
        device="cpu",
        verbose=0,
    )


# --- pilots ------------------------------------------------------------------------------


class _ObsNormalizer:
    """VecNormalize's observation transform, from its saved statistics."""

    def __init__(self, mean: np.ndarray | None, var: np.ndarray | None, clip: float,
                 epsilon: float):
        self.mean, self.var, self.clip, self.epsilon = mean, var, clip, epsilon

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.mean is None:
            return obs
        out = (obs - self.mean) / np.sqrt(self.var + self.epsilon)
        return np.clip(out, -self.clip, self.clip).astype(np.float32)

    @classmethod
    def from_file(cls, path: Path | None) -> _ObsNormalizer:
        if path is None or not path.is_file():
            return cls(None, None, 0.0, 0.0)
        import pickle

        with path.open("rb") as f:
            vn = pickle.load(f)
        if not getattr(vn, "norm_obs", False):
            return cls(None, None, 0.0, 0.0)
        return cls(vn.obs_rms.mean.astype(np.float32), vn.obs_rms.var.astype(np.float32),
                   float(vn.clip_obs), float(vn.epsilon))


class SB3Pilot:
    """A saved PPO model (``.zip``) and its observation statistics, deterministic."""

    def __init__(self, model_path: Path, vecnormalize_path: Path | None):
        from stable_baselines3 import PPO

        self.model = PPO.load(str(model_path), device="cpu")
        self.normalize = _ObsNormalizer.from_file(vecnormalize_path)
        self.name = str(model_path)

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        """Stateless (an MLP)."""

    def sizes(self) -> tuple[int, int]:
        """(observation size, action size) of the model's spaces."""
        return (int(np.prod(self.model.observation_space.shape)),
                int(np.prod(self.model.action_space.shape)))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        actions, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return np.asarray(actions, dtype=np.float32)


class NumpyPilot:
    """The actor of a trained policy, in numpy: observation stats, MLP, mean action."""

    def __init__(self, path: Path):
        try:
            with np.load(path, allow_pickle=False) as data:
                self.meta = json.loads(str(data["meta"]))
                self.weights = [data[f"w{i}"] for i in range(self.meta["layers"])]
                self.biases = [data[f"b{i}"] for i in range(self.meta["layers"])]
                mean = data["obs_mean"] if "obs_mean" in data else None
                var = data["obs_var"] if "obs_var" in data else None
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise IcarusUserError(
                    f"{path} holds pickled objects; a pilot file must be plain arrays "
                    "(re-export it with `icarus export RUN --format weights`)"
                ) from None
            raise IcarusUserError(f"{path}: not a readable pilot file ({exc})") from None
        except (OSError, EOFError, KeyError, TypeError, json.JSONDecodeError,
                zipfile.BadZipFile) as exc:
            raise IcarusUserError(
                f"{path}: not a readable pilot file ({type(exc).__name__}: {exc}); "
                "re-export it with `icarus export RUN --format weights`"
            ) from None
        if self.meta.get("normalized_obs") and mean is None:
            raise IcarusUserError(
                f"{path}: the pilot was trained on normalized observations but the file holds "
                "no observation statistics (obs_mean, obs_var); re-export it from its run with "
                "`icarus export RUN --format weights`"
            )
        shapes_ok = all(w.ndim == 2 for w in self.weights) and all(
            b.shape == (w.shape[0],) for w, b in zip(self.weights, self.biases, strict=True))
        if not shapes_ok:
            raise IcarusUserError(f"{path}: the layer shapes of this pilot do not chain")
        self.normalize = _ObsNormalizer(mean, var, self.meta.get("clip_obs", 10.0),
                                        self.meta.get("epsilon", 1e-8))
        self.activation: Callable[[np.ndarray], np.ndarray] = (
            np.tanh if self.meta["activation"] == "tanh" else (lambda x: np.maximum(x, 0.0))
        )
        self.name = str(path)

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        """Stateless (an MLP)."""

    def sizes(self) -> tuple[int, int]:
        """(observation size, action size) the network takes and gives."""
        return self.weights[0].shape[1], self.weights[-1].shape[0]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = self.normalize(obs)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i < last:
                x = self.activation(x)
        return np.clip(x, -1.0, 1.0).astype(np.float32)


def export_pilot(model_path: Path, vecnormalize_path: Path | None, out: Path,
                 meta: dict[str, Any] | None = None) -> Path:
    """Write the actor of a PPO model and its observation statistics as a small ``.npz``."""
    import torch
    from stable_baselines3 import PPO

    model = PPO.load(str(model_path), device="cpu")
    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    activation = "tanh" if any(
        isinstance(m, torch.nn.Tanh) for m in policy.mlp_extractor.policy_net
    ) else "relu"
    arrays: dict[str, np.ndarray] = {}
    for i, layer in enumerate(linears):
        arrays[f"w{i}"] = layer.weight.detach().numpy().astype(np.float32)
        arrays[f"b{i}"] = layer.bias.detach().numpy().astype(np.float32)
    norm = _ObsNormalizer.from_file(vecnormalize_path)
    info = {"layers": len(linears), "activation": activation, **(meta or {})}
    info["normalized_obs"] = norm.mean is not None
    if norm.mean is not None:
        arrays["obs_mean"], arrays["obs_var"] = norm.mean, norm.var
        info.update(clip_obs=norm.clip, epsilon=norm.epsilon)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez_compressed(tmp, meta=np.array(json.dumps(info)), **arrays)
    tmp.replace(out)
    return out
