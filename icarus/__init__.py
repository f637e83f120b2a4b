"""ICARUS: drone-racing reinforcement learning with swappable physics backends."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from .env import DroneRacingEnv, EnvConfig
from .observation import OBS_DIM, OBS_LAYOUT
from .tracks import Gate, Track, get_track
from .tracks.source import TrackSource

__version__ = "0.1.0"
__all__ = [
    "DroneRacingEnv",
    "EnvConfig",
    "Gate",
    "OBS_DIM",
    "OBS_LAYOUT",
    "Track",
    "get_track",
    "make_env",
]


def make_env(
    backend: str = "mujoco",
    track: str | Track | list | TrackSource = "straight-3",
    num_envs: int = 1,
    seed: int | None = None,
    config: EnvConfig | dict | None = None,
    **overrides: Any,
) -> DroneRacingEnv:
    """A batched racing env on ``backend`` (a registered name), ``num_envs`` drones.

    ``track``: a built-in name or a TOML file (every env flies it), a ``Track``, a list of
    them (a track per env: env i starts on ``track[i % len]``, later episodes draw from the
    list) or a ``TrackSource`` such as ``icarus.tracks.source.GeneratedTracks()`` (a new
    generated track every episode).

    ``config`` (an ``EnvConfig`` or a dict) and keyword ``overrides`` of its
    fields set everything else, for example ``drone="crazyflie"``,
    ``random_start_gate=True`` or ``physics_hz=240, control_hz=30``.
    """
    from .registry import build_env, get_backend

    return build_env(get_backend(backend), track=track, num_envs=num_envs, seed=seed,
                     config=config, **overrides)


def _make_vec(num_envs: int = 1, **kwargs: Any) -> DroneRacingEnv:
    return make_env(num_envs=num_envs, **kwargs)


if "icarus/Race-v0" not in gym.registry:
    gym.register(id="icarus/Race-v0", vector_entry_point="icarus:_make_vec")
