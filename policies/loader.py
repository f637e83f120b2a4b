"""Turn a ``--policy`` argument into a callable ``obs -> actions`` for an env."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from icarus.env import DroneRacingEnv
from icarus.errors import IcarusUserError
from icarus.registry import did_you_mean

from .scripted import ScriptedPilot


def _scripted(env: DroneRacingEnv) -> ScriptedPilot:
    return ScriptedPilot(env.drone, hover=env.track_arrays.hover)


PRETRAINED = Path(__file__).parent / "pretrained" / "straight3.npz"


def _pretrained(env: DroneRacingEnv) -> Any:
    from .sb3 import NumpyPilot

    return NumpyPilot(PRETRAINED)


# Named policies; paths to trained runs are handled by ``load_policy`` itself.
NAMED_POLICIES: dict[str, Callable[[DroneRacingEnv], Any]] = {
    "scripted": _scripted,
    "pretrained": _pretrained,
}


def resolve_policy_path(spec: str) -> Path:
    """The pilot file behind a path: a run directory, a ``.zip`` model or a ``.npz`` pilot.

    A run directory gives its ``pilot.npz`` (written at the end of training),
    else its newest checkpoint's ``model.zip``.
    """
    path = Path(spec)
    if path.is_dir():
        if (path / "pilot.npz").is_file():
            return path / "pilot.npz"
        for candidate in (path / "model.zip", path / "final" / "model.zip"):
            if candidate.is_file():
                return candidate
        checkpoints = sorted((path / "checkpoints").glob("step_*/model.zip"))
        if checkpoints:
            return checkpoints[-1]
        raise IcarusUserError(
            f"policy directory {path} holds no pilot.npz, model.zip or checkpoints/; "
            "point --policy at a run directory written by `icarus train --out`"
        )
    if path.is_file():
        if path.suffix not in (".zip", ".npz"):
            raise IcarusUserError(
                f"policy file {path}: expected a .zip (PPO model) or .npz (exported pilot)"
            )
        return path
    raise IcarusUserError(
        f"unknown policy {spec!r}: not a name ({', '.join(NAMED_POLICIES)}) and no such "
        f"file or directory{did_you_mean(spec, NAMED_POLICIES)}"
    )


def load_policy(spec: str, env: DroneRacingEnv) -> Any:
    """A policy for ``env``: a name in ``NAMED_POLICIES``, or a path (``resolve_policy_path``)."""
    if spec in NAMED_POLICIES:
        return NAMED_POLICIES[spec](env)
    path = resolve_policy_path(spec)
    if path.suffix == ".npz":
        from .sb3 import NumpyPilot

        return NumpyPilot(path)
    from .sb3 import SB3Pilot

    vecnormalize = path.parent / "vecnormalize.pkl"
    return SB3Pilot(path, vecnormalize if vecnormalize.is_file() else None)


def check_policy_spec(spec: str) -> None:
    """Fail early (before building envs) on a policy that cannot be loaded."""
    if spec not in NAMED_POLICIES:
        resolve_policy_path(spec)
