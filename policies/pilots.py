"""Pilots for evaluation: ``SB3Pilot`` (a saved PPO model plus its ``VecNormalize``
statistics) and ``NumpyPilot`` (an exported ``.npz`` of the actor network and the
observation statistics: small, torch-free, what the package ships as
``--policy pretrained``)."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from icarus.errors import IcarusUserError


class ObsNormalizer:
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
    def from_file(cls, path: Path | None) -> ObsNormalizer:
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
        self.normalize = ObsNormalizer.from_file(vecnormalize_path)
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
        self.normalize = ObsNormalizer(mean, var, self.meta.get("clip_obs", 10.0),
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
