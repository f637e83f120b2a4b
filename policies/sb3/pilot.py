"""A stable-baselines3 PPO model (.zip) as a pilot: for a run's own checkpoints; a
shipped pilot is a weights file that ``policies.pilots.NumpyPilot`` flies without SB3."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..pilots import ObsNormalizer


class SB3Pilot:
    """A saved PPO model (``.zip``, either learner: SB3's algorithm API) and its observation
    statistics, deterministic."""

    def __init__(self, model_path: Path, vecnormalize_path: Path | None):
        from ..learners import load_model

        self.model = load_model(Path(model_path))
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
        # a run with an action-bound cost acts in a wider box; the env's actions are [-1, 1]
        return np.clip(np.asarray(actions, dtype=np.float32), -1.0, 1.0)


# The pilot file format: 1 is the first; 2 adds the ``output`` key (a tanh-mean policy's
# last layer feeds tanh). A reader refuses a newer version rather than guess what it means.
