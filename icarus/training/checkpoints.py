"""The run directory: ``Run`` (checkpoints, final model, pilot) and checkpoint checks."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import sys
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import GENERATED, RunConfig
from ..drone import resolve_drone
from ..errors import IcarusUserError

CHECKPOINT_PREFIX = "step_"
PARTIAL_PREFIXES = (".tmp-", ".old-")  # folders of a write in progress (or killed)


def pilot_meta(config: RunConfig, track: str, trained_on: str, steps: int) -> dict[str, Any]:
    """What a run's pilot file records: its interface, what it was trained on, and the
    settings its own evaluation uses (``policies.export.eval_defaults``)."""
    from ..policies.export import eval_defaults, interface_meta

    c = config
    return {
        **interface_meta(c.env.drone, c.env.control_hz, c.env.observation),
        "trained_on": trained_on,
        "track": track,
        "backend": c.train.backend,
        "steps": steps,
        "seed": c.train.seed,
        "drone": c.env.drone_name,
        "drone_params": resolve_drone(c.env.drone).to_dict(),
        "control_hz": c.env.control_hz,
        "observation": c.env.observation,
        "env_defaults": eval_defaults(c.env.model_dump(include={"episode_time", "observation",
                                                                "camera"})
                                      | {"drone": c.env.drone}),
        **({"track_seeds": list(c.tracks.seeds), "generator": c.tracks.generator.model_dump()}
           if c.train.track == GENERATED else {}),
    }


# --- the run -----------------------------------------------------------------------------


@dataclass
class Run:
    """A training run bound to its directory."""

    config: RunConfig
    out: Path
    model: Any = None
    venv: Any = None
    curriculum: Any = None
    track_levels: Any = None  # the learning-progress level sampler of generated tracks
    wall_time: float = 0.0  # s spent in learn(), over all sessions of the run
    history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def checkpoints_dir(self) -> Path:
        return self.out / "checkpoints"

    def checkpoints(self) -> list[Path]:
        """Complete checkpoints, oldest first."""
        if not self.checkpoints_dir.is_dir():
            return []
        found = [p for p in self.checkpoints_dir.iterdir()
                 if p.is_dir() and p.name.startswith(CHECKPOINT_PREFIX)
                 and (p / "state.json").is_file()]
        return sorted(found, key=lambda p: int(p.name.removeprefix(CHECKPOINT_PREFIX)))

    def track_spec(self) -> str:
        """The track being trained on, as given (a name or a TOML path, not the track's name)."""
        return self.curriculum.track if self.curriculum else self.config.train.track

    def _state(self, reason: str) -> dict[str, Any]:
        return {
            "num_timesteps": int(self.model.num_timesteps),
            "reason": reason,
            "wall_time": self.wall_time + (time.time() - self._learn_t0
                                           if getattr(self, "_learn_t0", None) else 0.0),
            "track": self.track_spec(),
            "curriculum": self.curriculum.state_dict() if self.curriculum else None,
            "track_levels": self.track_levels.state_dict() if self.track_levels else None,
            "track_replay": self.venv.env_method("track_replay_state")[0],
        }

    def _write(self, folder: Path, reason: str) -> None:
        """Model, normalization statistics and state into ``folder``, atomically."""
        tmp = folder.with_name(f".tmp-{folder.name}-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        self.model.save(str(tmp / "model.zip"))
        if hasattr(self.venv, "obs_rms"):
            self.venv.save(str(tmp / "vecnormalize.pkl"))
        (tmp / "state.json").write_text(json.dumps(self._state(reason), indent=2) + "\n")
        _fsync_folder(tmp)
        if folder.exists():
            old = folder.with_name(f".old-{folder.name}-{os.getpid()}")
            folder.replace(old)
            tmp.replace(folder)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.replace(folder)

    def save_checkpoint(self, reason: str = "periodic") -> Path:
        folder = self.checkpoints_dir / f"{CHECKPOINT_PREFIX}{int(self.model.num_timesteps):010d}"
        self.checkpoints_dir.mkdir(parents=True, exist_ok=True)
        self._write(folder, reason)
        for old in self.checkpoints()[: -self.config.train.keep_checkpoints]:
            shutil.rmtree(old, ignore_errors=True)
        return folder

    def save_final(self) -> Path:
        from ..policies.export import export_pilot

        folder = self.out / "final"
        self._write(folder, "final")
        vn = folder / "vecnormalize.pkl"
        export_pilot(folder / "model.zip", vn if vn.is_file() else None, self.out / "pilot.npz",
                     meta=self.pilot_meta())
        return folder

    def pilot_meta(self) -> dict[str, Any]:
        return pilot_meta(self.config, self.track_spec(), self.venv.env_method("track_name")[0],
                          int(self.model.num_timesteps))

    @property
    def steps(self) -> int:
        """Env steps trained so far."""
        return int(self.model.num_timesteps)

    def remove_partial_writes(self) -> list[Path]:
        """Delete the ``.tmp-*`` / ``.old-*`` folders a killed write left behind."""
        removed = []
        for parent in (self.out, self.checkpoints_dir):
            if not parent.is_dir():
                continue
            for p in parent.iterdir():
                if p.is_dir() and p.name.startswith(PARTIAL_PREFIXES):
                    shutil.rmtree(p, ignore_errors=True)
                    removed.append(p)
        return removed

    def resume_checkpoint(self) -> tuple[Path, dict[str, Any]]:
        """The newest usable checkpoint (or ``final/``) and its state.

        Damaged ones are reported on stderr (which file, why, what is used instead) and,
        under ``checkpoints/``, moved aside to ``.corrupt-step_N``.
        """
        self.remove_partial_writes()
        candidates = self.checkpoints()
        final = self.out / "final"
        if (final / "state.json").is_file():
            # final/ is the newest unless checkpoints were written after it (a later session).
            last = (int(candidates[-1].name.removeprefix(CHECKPOINT_PREFIX)) if candidates
                    else -1)
            final_steps = _steps_of(final)
            if final_steps is None or final_steps >= last:  # None: damaged, report it
                candidates = [*candidates, final]
        normalized = self.config.train.normalize_obs or self.config.train.normalize_reward
        bad: list[tuple[Path, str]] = []
        for folder in reversed(candidates):
            problem = checkpoint_problem(folder, normalized)
            if problem is None:
                for damaged, why in bad:
                    print(f"warning: checkpoint {damaged}: {why}; resuming from {folder} "
                          "instead", file=sys.stderr, flush=True)
                    _move_aside(damaged)
                return folder, json.loads((folder / "state.json").read_text())
            bad.append((folder, problem))
        if not bad:
            raise IcarusUserError(f"--resume {self.out}: no checkpoint found in "
                                  f"{self.checkpoints_dir}")
        reasons = "; ".join(f"{p.name}: {why}" for p, why in bad)
        raise IcarusUserError(
            f"--resume {self.out}: no usable checkpoint in {self.out} ({reasons}); start a "
            "new run with --out, or restore a checkpoint folder from a backup"
        )


def _steps_of(folder: Path) -> int | None:
    try:
        return int(json.loads((folder / "state.json").read_text())["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def checkpoint_problem(folder: Path, normalized: bool = True) -> str | None:
    """Why the checkpoint in ``folder`` cannot be resumed from (naming the file), or None.

    Checks without loading the model: ``state.json`` parses with an integer step count,
    ``model.zip`` is a zip whose members pass their CRCs and holds SB3's ``data`` and
    ``policy.pth``, ``vecnormalize.pkl`` (required when the run normalizes) unpickles to
    statistics. The pickle is the run's own, the same file resume loads anyway.
    """
    state_file = folder / "state.json"
    try:
        state = json.loads(state_file.read_text())
        steps = state["num_timesteps"]
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
            raise ValueError(f"num_timesteps is {steps!r}, not a step count")
    except FileNotFoundError:
        return "state.json is missing"
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"state.json is unreadable ({type(exc).__name__}: {exc})"
    model = folder / "model.zip"
    try:
        with zipfile.ZipFile(model) as z:
            broken = z.testzip()
            if broken is not None:
                raise zipfile.BadZipFile(f"CRC mismatch in member {broken!r}")
            missing = {"data", "policy.pth"} - set(z.namelist())
            if missing:
                raise zipfile.BadZipFile(f"members {sorted(missing)} missing")
            json.loads(z.read("data"))
    except FileNotFoundError:
        return "model.zip is missing"
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        return f"model.zip is truncated or corrupt ({type(exc).__name__}: {exc})"
    vn = folder / "vecnormalize.pkl"
    if vn.is_file():
        try:
            with vn.open("rb") as f:
                stats = pickle.load(f)
            if not hasattr(stats, "obs_rms"):
                raise ValueError(f"holds a {type(stats).__name__}, not VecNormalize statistics")
        except Exception as exc:  # noqa: BLE001 - any unpickling failure means "corrupt"
            return f"vecnormalize.pkl is truncated or corrupt ({type(exc).__name__}: {exc})"
    elif normalized:
        return "vecnormalize.pkl is missing (the run normalizes observations)"
    return None


def _move_aside(folder: Path) -> None:
    """Rename a damaged ``checkpoints/step_N`` to ``.corrupt-step_N`` (kept, never picked)."""
    if folder.parent.name != "checkpoints":
        return  # final/ is rewritten at the end of the resumed session
    target = folder.with_name(f".corrupt-{folder.name}")
    shutil.rmtree(target, ignore_errors=True)
    try:
        folder.replace(target)
    except OSError:
        pass


def _fsync_folder(folder: Path) -> None:
    """Flush the files of ``folder`` and the folder itself to disk (before the rename)."""
    for p in folder.iterdir():
        fd = os.open(p, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
