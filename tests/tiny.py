"""The tiny training recipe the training tests share: seconds, not minutes.

16 drones, 32-step rollouts (512 env-steps), 1 s episodes so that some end.
"""

from __future__ import annotations

from typing import Any

from icarus.files import write_toml


def tiny_config(curriculum: dict[str, Any] | None = None, **train: Any) -> str:
    """A run config (TOML text) of the tiny recipe; ``train`` keys override its [train]."""
    data: dict[str, Any] = {
        "env": {"episode_time": 1.0},
        "train": {"num_envs": 16, "n_steps": 32, "batch_size": 256, "n_epochs": 2,
                  "checkpoint_every": 1024, "eval_episodes": 0, **train},
    }
    if curriculum is not None:
        data["curriculum"] = curriculum
    return write_toml(data)
