"""Turn a ``--policy`` argument into a callable ``obs -> actions`` for an env."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from icarus.env import DroneRacingEnv
from icarus.errors import IcarusUserError
from icarus.registry import did_you_mean

from .scripted import ScriptedPilot


def _scripted(env: DroneRacingEnv) -> ScriptedPilot:
    return ScriptedPilot(env.drone, hover=env.track_arrays.hover)


# Named policies; paths to trained runs are handled by ``load_policy`` itself.
NAMED_POLICIES: dict[str, Callable[[DroneRacingEnv], Any]] = {"scripted": _scripted}


def load_policy(spec: str, env: DroneRacingEnv) -> Any:
    """A policy for ``env`` from a name in ``NAMED_POLICIES``."""
    if spec in NAMED_POLICIES:
        return NAMED_POLICIES[spec](env)
    raise IcarusUserError(f"unknown policy {spec!r}{did_you_mean(spec, NAMED_POLICIES)}")


def check_policy_spec(spec: str) -> None:
    """Fail early (before building envs) on a policy that cannot be loaded."""
    if spec not in NAMED_POLICIES:
        raise IcarusUserError(f"unknown policy {spec!r}{did_you_mean(spec, NAMED_POLICIES)}")
