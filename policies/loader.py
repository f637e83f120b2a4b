"""Turn a ``--policy`` argument into a callable ``obs -> actions`` for an env."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from icarus.env import DroneRacingEnv
from icarus.errors import IcarusUserError, did_you_mean

from .scripted import ScriptedPilot


def _scripted(env: DroneRacingEnv) -> ScriptedPilot:
    return ScriptedPilot(env.drone, hover=env.track_batch.hover)


PILOTS_DIR = Path(__file__).parent / "pretrained"
#: The shipped pilots: name -> weights-only file in ``PILOTS_DIR`` (its meta says what it was
#: trained on and which backends it is meant to fly; ``icarus pilots`` lists them).
SHIPPED_PILOTS: dict[str, str] = {
    "pretrained": "straight3.npz",
    "crazyflow-straight3": "crazyflow-straight3.npz",
    "crazyflow-circle8": "crazyflow-circle8.npz",
    "generalist": "generalist.npz",
    # course pilots of the racing benchmark (configs/racing/, docs/results.md "Racing")
    "split-s-racer": "split-s-racer.npz",
    "split-s-aigp": "split-s-aigp.npz",
    "circle-8-racer": "circle-8-racer.npz",
    "circle-8-aigp": "circle-8-aigp.npz",
    "grandprix-17-racer": "grandprix-17-racer.npz",
    "grandprix-17-aigp": "grandprix-17-aigp.npz",
    # pilots without pose (configs/deployable/, docs/results.md "Pilots without pose")
    "straight-3-deployable": "straight-3-deployable.npz",
    "circle-8-deployable": "circle-8-deployable.npz",
}
PRETRAINED = PILOTS_DIR / SHIPPED_PILOTS["pretrained"]

# Named policies; paths to trained runs are handled by ``load_policy`` itself.
NAMED_POLICIES: dict[str, Callable[[DroneRacingEnv], Any] | None] = {
    "scripted": _scripted, **dict.fromkeys(SHIPPED_PILOTS)}


def shipped_pilots() -> list[dict[str, Any]]:
    """What each shipped pilot was made for: name, drone, track, backend, observation,
    state_source ("truth" or "estimate": what its state observation was built from in
    training), intended_for (the backends it is meant to fly), episode_time (its file's,
    or None)."""
    import json

    import numpy as np

    out = []
    for name, file in SHIPPED_PILOTS.items():
        with np.load(PILOTS_DIR / file, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
        out.append({"name": name, "drone": meta.get("drone"),
                    "track": meta.get("track", meta.get("trained_on")),
                    "backend": meta.get("backend"),
                    "observation": meta.get("observation", "race39"),
                    # what its state observation is built from ([env] state_source)
                    "state_source": meta.get("env_defaults", {}).get(
                        "state_source", meta.get("state_source", "truth")),
                    "control_hz": meta.get("control_hz"),
                    "intended_for": meta.get("intended_for", [meta.get("backend")]),
                    "episode_time": meta.get("env_defaults", {}).get("episode_time"),
                    "command": meta.get("command")})
    return out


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


def _refuse_pickle(path: Path) -> None:
    raise IcarusUserError(
        f"{path} is a stable-baselines3 model: loading it unpickles Python objects, which "
        "runs any code the file's author put in it. Fly a weights-only pilot instead (the "
        "run's pilot.npz, or `icarus export RUN --format weights`), or pass --allow-pickle "
        "if you trust where the file came from"
    )


def load_policy(spec: str, env: DroneRacingEnv, allow_pickle: bool = False,
                warn: Callable[[str], None] | None = None, strict: bool = False) -> Any:
    """A policy for ``env``: a name in ``NAMED_POLICIES``, or a path (``resolve_policy_path``).

    Weights-only ``.npz`` pilots never unpickle. A ``.zip`` model does, so it is refused
    unless ``allow_pickle`` says the caller trusts it. The policy's observation and action
    sizes are checked against the env's; a pilot that records another drone or control
    rate than the env's is reported through ``warn`` (default: ``warnings.warn``), or
    refused with ``strict``. A ``.zip`` of a run that normalized observations needs its
    ``vecnormalize.pkl``.
    """
    if spec == "scripted":
        return _scripted(env)
    path = PILOTS_DIR / SHIPPED_PILOTS[spec] if spec in SHIPPED_PILOTS else \
        resolve_policy_path(spec)
    meta: dict[str, Any] = {}
    if path.suffix == ".npz":
        from .pilots import NumpyPilot

        pilot = NumpyPilot(path)
        meta = pilot.meta
    else:
        if not allow_pickle:
            _refuse_pickle(path)
        from .sb3.pilot import SB3Pilot

        vecnormalize = path.parent / "vecnormalize.pkl"
        run_config = _run_config_of(path)
        if run_config is not None:
            env_table = run_config.get("env", {})
            meta = {"drone": env_table.get("drone", "racer"),
                    "control_hz": env_table.get("control_hz", 50),
                    "observation": env_table.get("observation", "race39")}
            if run_config.get("train", {}).get("normalize_obs", True) and not \
                    vecnormalize.is_file():
                raise IcarusUserError(
                    f"{path}: its run trained with normalize_obs = true, but "
                    f"{vecnormalize} is missing; without it the pilot would fly on "
                    "unnormalized observations"
                )
        pilot = SB3Pilot(path, vecnormalize if vecnormalize.is_file() else None)
    check_policy_sizes(pilot, path, env)
    differences = pilot_differences(meta, env)
    if differences:
        message = (f"policy {spec} was made for another world than this env: "
                   + "; ".join(differences))
        if strict:
            raise IcarusUserError(message + " (drop --strict to fly it anyway)")
        if warn is None:
            import warnings

            warnings.warn(message, stacklevel=2)
        else:
            warn(message)
    return pilot


def pilot_differences(meta: dict[str, Any], env: DroneRacingEnv) -> list[str]:
    """What differs between the drone and control rate a pilot records and ``env``'s."""
    from icarus.drone import resolve_drone

    out = []
    recorded = meta.get("drone_params") or meta.get("drone")
    if recorded is not None:
        try:
            drone = resolve_drone(recorded)
        except IcarusUserError:
            drone = None
        if drone is None:
            out.append(f"drone {meta.get('drone')!r} (unknown here) vs {env.drone.name!r}")
        elif drone.model_copy(update={"name": env.drone.name, "description": "",
                                      "source": ""}) != \
                env.drone.model_copy(update={"description": "", "source": ""}):
            fields = [k for k, v in drone.to_dict().items()
                      if k not in ("name", "description", "source")
                      and env.drone.to_dict().get(k) != v]
            out.append(f"drone {drone.name!r} vs {env.drone.name!r} (differs in "
                       f"{', '.join(fields)})")
    hz = meta.get("control_hz")
    if hz is not None and int(hz) != env.config.control_hz:
        out.append(f"control rate {hz} Hz vs {env.config.control_hz} Hz")
    observation = meta.get("observation", "race39")
    if observation != env.config.observation:
        out.append(f"observation {observation!r} vs {env.config.observation!r} (set [env] "
                   f"observation = {observation!r})")
    layout = meta.get("obs_layout")
    if layout is not None:
        here = {name: [s.start, s.stop] for name, s in env.obs_layout.items()}
        if {k: list(v) for k, v in layout.items()} != here:
            changed = sorted(set(layout) ^ set(here)
                             | {k for k in set(layout) & set(here) if list(layout[k]) != here[k]})
            out.append(f"observation layout differs ({', '.join(changed)})")
    return out


def find_run_config(path: Path) -> Path | None:
    """The config.toml of the training run ``path`` belongs to: the run directory itself, or
    a file in it, in its ``final/`` or in a ``checkpoints/step_N/``."""
    folder = path if path.is_dir() else path.parent
    return next((d / "config.toml" for d in (folder, folder.parent, folder.parent.parent)
                 if (d / "config.toml").is_file()), None)


def _run_config_of(path: Path) -> dict[str, Any] | None:
    from icarus.files import read_toml

    config = find_run_config(path)
    return None if config is None else read_toml(config, "run config")


def pilot_file_meta(spec: str) -> dict[str, Any]:
    """The metadata of a shipped pilot or a ``.npz`` pilot file (empty for anything else)."""
    import json

    import numpy as np

    if spec in SHIPPED_PILOTS:
        path = PILOTS_DIR / SHIPPED_PILOTS[spec]
    elif spec in NAMED_POLICIES:
        return {}
    else:
        path = resolve_policy_path(spec)
    if path.suffix != ".npz":
        return {}
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["meta"])) if "meta" in data else {}
    except Exception:  # noqa: BLE001 - a broken file: loading the pilot names the problem
        return {}


def home_track(spec: str) -> str | None:
    """The one course the pilot ``spec`` was trained on (a built-in name or a track file that
    still exists), from its run's config.toml or its pilot file; None for a pilot of many
    tracks (generated, a list, a curriculum) or when its files do not say."""
    if spec in NAMED_POLICIES and spec not in SHIPPED_PILOTS:
        return None
    config = None if spec in SHIPPED_PILOTS else find_run_config(Path(spec))
    if config is not None:
        from icarus.files import read_toml

        data = read_toml(config, "run config")
        if data.get("curriculum", {}).get("enabled"):
            return None
        track = data.get("train", {}).get("track")
    else:
        track = pilot_file_meta(spec).get("track")
    if not isinstance(track, str):
        return None
    from icarus.config import GENERATED
    from icarus.tracks import get_track

    if track == GENERATED:
        return None
    try:
        get_track(track)
    except IcarusUserError:  # a file that moved, a name of a newer version
        return None
    return track


def training_tracks(spec: str) -> tuple[tuple[int, int], dict[str, Any]] | None:
    """(seed range, generator settings) of the generated tracks the pilot ``spec`` trained
    on, from its run's config.toml or its pilot file; None if it trained on no generated
    tracks (or its files do not say)."""
    if spec in NAMED_POLICIES and spec not in SHIPPED_PILOTS:
        return None
    config = None if spec in SHIPPED_PILOTS else find_run_config(Path(spec))
    if config is not None:
        from icarus.config import GENERATED, TracksConfig
        from icarus.files import read_toml

        data = read_toml(config, "run config")
        if data.get("train", {}).get("track") != GENERATED:
            return None
        tracks = TracksConfig.model_validate(data.get("tracks", {}))
        return tuple(tracks.seeds), tracks.generator.model_dump()
    meta = pilot_file_meta(spec)
    if "track_seeds" in meta:
        return tuple(meta["track_seeds"]), dict(meta.get("generator") or {})
    return None


def run_env_table(spec: str) -> tuple[dict[str, Any], Path] | None:
    """The env settings a ``--policy`` flies with by default, and where they come from: the
    ``[env]`` table of the training run behind a path, else what a pilot file records (its
    observation layout and its ``env_defaults``: the generalist's 60 s episodes, a course
    pilot's drone); None for the scripted pilot and files that record nothing."""
    if spec == "scripted":
        return None
    config = None if spec in SHIPPED_PILOTS else find_run_config(Path(spec))
    if config is None:
        meta = pilot_file_meta(spec)
        if not (meta.get("observation") or meta.get("env_defaults")):
            return None
        source = PILOTS_DIR / SHIPPED_PILOTS[spec] if spec in SHIPPED_PILOTS else Path(spec)
        return ({"observation": meta.get("observation", "race39"),
                 **meta.get("env_defaults", {})}, source)
    from icarus.files import read_toml

    return dict(read_toml(config, "run config").get("env", {})), config


def check_policy_sizes(pilot: Any, path: Path, env: DroneRacingEnv) -> None:
    """A clear error when the policy's input or output size is not the env's."""
    obs_size, action_size = pilot.sizes()
    env_obs = env.single_observation_space.shape[0]
    env_action = env.single_action_space.shape[0]
    if (obs_size, action_size) != (env_obs, env_action):
        raise IcarusUserError(
            f"policy {path} takes observations of size {obs_size} and gives actions of size "
            f"{action_size}, but this env has observations of size {env_obs} and actions of "
            f"size {env_action}; it was trained for another observation layout"
        )


def check_policy_spec(spec: str, allow_pickle: bool = False) -> None:
    """Fail early (before building envs) on a policy that cannot be loaded."""
    if spec not in NAMED_POLICIES:
        path = resolve_policy_path(spec)
        if path.suffix == ".zip" and not allow_pickle:
            _refuse_pickle(path)
