"""``LearningProgressCallback``: sample generated-track difficulty levels by learning progress.

Each level's success is tracked by two exponential moving averages over its finished
episodes, a fast one and a slow one; their gap is the level's learning progress (it is
large where success is changing, up or down, and near zero on levels already mastered or
still out of reach). At the end of every rollout the level weights become

    p_k = (1 - explore) * LP_k / sum(LP) + explore / levels

(uniform while nothing has been measured), and the env's track source draws the next
episodes' levels from them (``RaceVecEnv.set_level_weights``). This is the bidirectional
learning-progress sampler of Kanitscheider et al. 2021 applied to generator levels, as in
the procedural-track curricula the generalization issue cites. TensorBoard gets
``tracks/level_mix/<k>`` (share of this rollout's episodes), ``tracks/success/<k>`` (slow
average) and ``tracks/progress/<k>``. Episodes that replay a failed track (``[tracks]
replay``) are left out of the averages: they are the level's hardest tracks, drawn again
on purpose, and would read as a level whose success fell.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class LearningProgressCallback(BaseCallback):
    """Level weights from the fast/slow success gap per level."""

    def __init__(self, levels: int, fast: float = 0.1, slow: float = 0.02,
                 explore: float = 0.2, verbose: int = 0):
        super().__init__(verbose)
        self.levels = int(levels)
        self.fast_rate, self.slow_rate, self.explore = float(fast), float(slow), float(explore)
        self.fast = np.zeros(self.levels)
        self.slow = np.zeros(self.levels)
        self.seen = np.zeros(self.levels, dtype=np.int64)
        self._rollout_counts = np.zeros(self.levels, dtype=np.int64)
        self.weights = np.full(self.levels, 1.0 / self.levels)

    def record(self, level: int, success: bool) -> None:
        """One finished episode of ``level``."""
        x = float(success)
        if self.seen[level] == 0:
            self.fast[level] = self.slow[level] = x
        else:
            self.fast[level] += self.fast_rate * (x - self.fast[level])
            self.slow[level] += self.slow_rate * (x - self.slow[level])
        self.seen[level] += 1
        self._rollout_counts[level] += 1

    def progress(self) -> np.ndarray:
        return np.abs(self.fast - self.slow)

    def update_weights(self) -> np.ndarray:
        lp = self.progress()
        if lp.sum() <= 1e-9 or (self.seen == 0).all():
            weights = np.full(self.levels, 1.0 / self.levels)
        else:
            weights = (1.0 - self.explore) * lp / lp.sum() + self.explore / self.levels
        self.weights = weights
        return weights

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            if "track_level" in info and not info.get("track_replay", False):
                self.record(int(info["track_level"]), bool(info.get("success", False)))
        return True

    def _on_rollout_end(self) -> None:
        counts = self._rollout_counts
        total = max(1, int(counts.sum()))
        lp = self.progress()
        for k in range(self.levels):
            self.logger.record(f"tracks/level_mix/{k}", counts[k] / total)
            self.logger.record(f"tracks/success/{k}", float(self.slow[k]))
            self.logger.record(f"tracks/progress/{k}", float(lp[k]))
        self._rollout_counts[:] = 0
        self.training_env.env_method("set_level_weights", self.update_weights().tolist())

    def state_dict(self) -> dict[str, Any]:
        return {"fast": self.fast.tolist(), "slow": self.slow.tolist(),
                "seen": self.seen.tolist(), "weights": self.weights.tolist()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.fast = np.asarray(state["fast"], dtype=np.float64)
        self.slow = np.asarray(state["slow"], dtype=np.float64)
        self.seen = np.asarray(state["seen"], dtype=np.int64)
        self.weights = np.asarray(state["weights"], dtype=np.float64)

    def _on_training_start(self) -> None:
        self.training_env.env_method("set_level_weights", self.weights.tolist())
