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


class ObservationHistory:
    """``length`` observations of each env, ``stride`` control steps apart, newest first,
    flattened: what a pilot with ``history`` > 1 reads (this step's, the one ``stride``
    steps before, ...). Rows start as zeros (an episode's first steps see zeros for the
    observations before it); ``reset(ids)`` clears rows for a new episode."""

    def __init__(self, length: int, stride: int = 1):
        if length < 1 or stride < 1:
            raise IcarusUserError(f"history {length}, stride {stride}: give 1 or more of each")
        self.length, self.stride = length, stride
        self._picked = np.arange(length) * stride
        self.buffer: np.ndarray | None = None

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        if self.buffer is None:
            return
        if env_ids is None:
            self.buffer[:] = 0.0
        else:
            self.buffer[env_ids] = 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.length == 1:
            return obs
        if self.buffer is None or self.buffer.shape[0] != obs.shape[0] or \
                self.buffer.shape[2] != obs.shape[1]:
            self.buffer = np.zeros((obs.shape[0], self._picked[-1] + 1, obs.shape[1]),
                                   dtype=np.float32)
        self.buffer[:, 1:] = self.buffer[:, :-1]
        self.buffer[:, 0] = obs
        return self.buffer[:, self._picked].reshape(obs.shape[0], -1)


FORMAT_VERSION = 2


def check_format(meta: dict, path: Path) -> None:
    """Refuse a pilot file written by a newer ICARUS (its ``format_version`` is above
    ``FORMAT_VERSION``), naming both versions and the fix."""
    version = meta.get("format_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise IcarusUserError(f"{path}: format_version {version!r} is not a pilot file "
                              "version (1, 2, ...); export it again with "
                              "`icarus export RUN --format weights`")
    if version > FORMAT_VERSION:
        raise IcarusUserError(f"{path}: pilot file format {version} is newer than this ICARUS "
                              f"reads (up to {FORMAT_VERSION}); upgrade ICARUS, or export "
                              "the pilot again with this version")


def pilot_output(meta: dict, path: Path) -> str:
    """What a pilot file's last layer feeds: ``"linear"`` (files without the key) or
    ``"tanh"`` (a tanh-mean policy); an unknown value is refused."""
    output = meta.get("output", "linear")
    if output not in ("linear", "tanh"):
        raise IcarusUserError(f"{path}: unknown output {output!r} (this ICARUS knows "
                              "'linear' and 'tanh'); export it again with this version")
    return output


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
        check_format(self.meta, path)
        if self.meta.get("normalized_obs") and mean is None:
            raise IcarusUserError(
                f"{path}: the pilot was trained on normalized observations but the file holds "
                "no observation statistics (obs_mean, obs_var); re-export it from its run with "
                "`icarus export RUN --format weights`"
            )
        self.gru = None
        recurrent = self.meta.get("recurrent")
        if recurrent:  # a GRU cell after layer `after_layer` (a distilled recurrent student)
            try:
                with np.load(path, allow_pickle=False) as data:
                    self.gru = tuple(data[k] for k in ("gru_w_ih", "gru_w_hh", "gru_b_ih",
                                                       "gru_b_hh"))
            except (KeyError, ValueError) as exc:
                raise IcarusUserError(f"{path}: a recurrent pilot without its GRU arrays "
                                      f"({exc})") from None
            self.gru_after = int(recurrent.get("after_layer", 0))
            self.hidden_size = int(recurrent["hidden"])
        self.hidden: np.ndarray | None = None
        widths = [w.shape[0] for w in self.weights]
        if self.gru is not None:
            widths[self.gru_after] = self.hidden_size
        shapes_ok = all(w.ndim == 2 for w in self.weights) and all(
            b.shape == (w.shape[0],) for w, b in zip(self.weights, self.biases, strict=True)
        ) and all(self.weights[i + 1].shape[1] == widths[i] for i in range(len(widths) - 1))
        if self.gru is not None:
            w_ih, w_hh, b_ih, b_hh = self.gru
            h3 = 3 * self.hidden_size
            shapes_ok = shapes_ok and w_ih.shape == (h3, self.weights[self.gru_after].shape[0]) \
                and w_hh.shape == (h3, self.hidden_size) and b_ih.shape == b_hh.shape == (h3,)
        if not shapes_ok:
            raise IcarusUserError(f"{path}: the layer shapes of this pilot do not chain")
        self.normalize = ObsNormalizer(mean, var, self.meta.get("clip_obs", 10.0),
                                        self.meta.get("epsilon", 1e-8))
        self.activation: Callable[[np.ndarray], np.ndarray] = (
            np.tanh if self.meta["activation"] == "tanh" else (lambda x: np.maximum(x, 0.0))
        )
        self.name = str(path)
        self.tanh_output = pilot_output(self.meta, path) == "tanh"
        # a pilot that reads its last `history` observations (a distilled student's stack)
        history = self.meta.get("history", 1)
        if not isinstance(history, int) or history < 1 or \
                self.weights[0].shape[1] % history:
            raise IcarusUserError(f"{path}: history {history!r} does not divide the network's "
                                  f"{self.weights[0].shape[1]} inputs")
        self.history = ObservationHistory(history, int(self.meta.get("history_stride", 1)))

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        """Start new episodes in rows ``env_ids`` (all if None): forget their history and a
        recurrent pilot's memory (an MLP without history is stateless)."""
        self.history.reset(env_ids)
        if self.hidden is not None:
            if env_ids is None:
                self.hidden[:] = 0.0
            else:
                self.hidden[env_ids] = 0.0

    def _gru(self, x: np.ndarray) -> np.ndarray:
        """One step of the GRU cell (torch.nn.GRUCell's equations) on inputs ``x``."""
        w_ih, w_hh, b_ih, b_hh = self.gru
        if self.hidden is None or self.hidden.shape[0] != x.shape[0]:
            self.hidden = np.zeros((x.shape[0], self.hidden_size), dtype=np.float32)
        h = self.hidden
        gi, gh = x @ w_ih.T + b_ih, h @ w_hh.T + b_hh
        n_ = self.hidden_size
        r = 1.0 / (1.0 + np.exp(-(gi[:, :n_] + gh[:, :n_])))
        z = 1.0 / (1.0 + np.exp(-(gi[:, n_:2 * n_] + gh[:, n_:2 * n_])))
        n = np.tanh(gi[:, 2 * n_:] + r * gh[:, 2 * n_:])
        self.hidden = ((1.0 - z) * n + z * h).astype(np.float32)
        return self.hidden

    def sizes(self) -> tuple[int, int]:
        """(observation size, action size) the network takes and gives (the size of one
        observation for a pilot with history)."""
        return self.weights[0].shape[1] // self.history.length, self.weights[-1].shape[0]

    def raw_action(self, obs: np.ndarray) -> np.ndarray:
        """The network's mean action before the clip to [-1, 1] (where a mean past the bound
        shows; ``benchmarks/action_saturation.py``; a tanh-mean pilot's stays inside).
        Advances the history as a call does."""
        x = self.normalize(self.history(obs))
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w.T + b
            if i < last:
                x = self.activation(x)
            if self.gru is not None and i == self.gru_after:
                x = self._gru(x)
        return np.tanh(x) if self.tanh_output else x

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.raw_action(obs), -1.0, 1.0).astype(np.float32)


# --- the catalog of shipped pilots -------------------------------------------------------

#: The measured flights behind the catalog: ``benchmarks/pilot_records.py`` writes it.
