"""The run directory: ``RunDirectory`` (the one writer and reader of checkpoint folders, for
PPO and DAgger), ``Run`` (a PPO run's checkpoints, final model, pilot) and checkpoint checks.

A folder is written into ``.tmp-NAME-PID``, flushed to disk and renamed into place. Replacing
an existing folder takes two renames (``NAME`` to ``.old-NAME-PID``, then the new copy to
``NAME``), and between them the complete copies are the ``.old-`` and ``.tmp-`` folders: on
resume ``RunDirectory.recover_partial_writes`` promotes a complete one (decided by the same
checks that pick the checkpoint to resume from) and deletes the rest, so a kill at any
moment leaves a complete copy that resume finds. The parent folder is flushed after each
rename, so the rename itself survives a power cut.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import GENERATED, RunConfig
from ..drone import resolve_drone
from ..errors import IcarusUserError

CHECKPOINT_PREFIX = "step_"
PARTIAL_PREFIXES = (".tmp-", ".old-")  # folders of a write in progress (or killed)


def pilot_meta(config: RunConfig, track: str, trained_on: str, steps: int,
               out: Path | None = None) -> dict[str, Any]:
    """What a run's pilot file records: its interface, what it was trained on, the
    settings its own evaluation uses (``policies.export.eval_defaults``) and the stages of
    the run in ``out`` (``stages.stage_summary``)."""
    from ..policies.export import eval_defaults, interface_meta
    from .stages import stage_summary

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
        **({"stages": stage_summary(out)} if out is not None else {}),
    }


# --- the run directory -------------------------------------------------------------------


@dataclass
class RunDirectory:
    """The checkpoint folders of the run in ``out`` (``checkpoints/step_N/`` and ``final/``):
    the one writer (atomic, crash-safe), pruning, recovery and the choice of the folder to
    resume from. ``problem(folder)`` says why a folder cannot be resumed from (naming the
    file), or None: ``checkpoint_problem`` for PPO, ``student_checkpoint_problem`` for
    DAgger."""

    out: Path
    problem: Callable[[Path], str | None]

    @property
    def checkpoints_dir(self) -> Path:
        return self.out / "checkpoints"

    @property
    def final_dir(self) -> Path:
        return self.out / "final"

    def checkpoint_dir(self, steps: int) -> Path:
        return self.checkpoints_dir / f"{CHECKPOINT_PREFIX}{int(steps):010d}"

    def checkpoints(self) -> list[Path]:
        """Complete checkpoints (those with a ``state.json``), oldest first."""
        if not self.checkpoints_dir.is_dir():
            return []
        found = [p for p in self.checkpoints_dir.iterdir()
                 if p.is_dir() and p.name.startswith(CHECKPOINT_PREFIX)
                 and p.name.removeprefix(CHECKPOINT_PREFIX).isdigit()
                 and (p / "state.json").is_file()]
        return sorted(found, key=lambda p: int(p.name.removeprefix(CHECKPOINT_PREFIX)))

    def write(self, folder: Path, fill: Callable[[Path], None]) -> Path:
        """``fill(tmp)`` writes the files into a temporary folder, which then replaces
        ``folder`` (see the module docstring: a complete copy exists at every moment)."""
        tmp = folder.with_name(f".tmp-{folder.name}-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        fill(tmp)
        _fsync_folder(tmp)
        _swap_in(tmp, folder)
        return folder

    def save_checkpoint(self, steps: int, fill: Callable[[Path], None], keep: int) -> Path:
        """``checkpoints/step_N`` for ``steps``, then only the newest ``keep`` kept."""
        self.checkpoints_dir.mkdir(parents=True, exist_ok=True)
        folder = self.write(self.checkpoint_dir(steps), fill)
        self.prune(keep)
        return folder

    def prune(self, keep: int) -> None:
        """Delete all but the newest ``keep`` checkpoints."""
        for old in self.checkpoints()[: -keep] if keep > 0 else []:
            shutil.rmtree(old, ignore_errors=True)

    def recover_partial_writes(self) -> list[Path]:
        """Finish or undo the writes a killed session left (``.tmp-*`` / ``.old-*``).

        A complete ``.tmp-NAME-PID`` is the newest copy of ``NAME`` (it is complete only
        after its files were flushed, before the renames), so it replaces ``NAME``; a
        complete ``.old-NAME-PID`` is the previous copy, promoted only where ``NAME`` is
        gone (a kill between the two renames of a swap). Everything else is deleted.
        Returns the folders deleted; each promotion is reported on stderr."""
        removed = []
        for parent, allowed in ((self.out, lambda n: n == "final"),
                                (self.checkpoints_dir,
                                 lambda n: n.startswith(CHECKPOINT_PREFIX))):
            if not parent.is_dir():
                continue
            copies: dict[str, list[Path]] = {}
            for p in sorted(parent.iterdir()):
                if p.is_dir() and p.name.startswith(PARTIAL_PREFIXES):
                    copies.setdefault(_target_name(p.name), []).append(p)
            for name, found in copies.items():
                target = parent / name if name and allowed(name) else None
                best = None
                if target is not None:
                    usable = [p for p in found if (p.name.startswith(".tmp-")
                                                   or not target.exists())
                              and self.problem(p) is None]
                    # the newest write first: a .tmp- before an .old-, then more steps
                    usable.sort(key=lambda p: (p.name.startswith(".tmp-"), _steps_of(p) or -1))
                    best = usable[-1] if usable else None
                for p in found:
                    if p is not best:
                        shutil.rmtree(p, ignore_errors=True)
                        removed.append(p)
                if best is not None:
                    print(f"note: {target} restored from {best.name}, a complete copy that a "
                          "killed write left", file=sys.stderr, flush=True)
                    _swap_in(best, target)
        return removed

    def resume_checkpoint(self) -> tuple[Path, dict[str, Any]]:
        """The newest usable checkpoint (or ``final/``) and its state.

        Partial writes are recovered first. Damaged folders are reported on stderr (which
        file, why, what is used instead) and, under ``checkpoints/``, moved aside to
        ``.corrupt-step_N``.
        """
        self.recover_partial_writes()
        candidates = self.checkpoints()
        final = self.final_dir
        if (final / "state.json").is_file():
            # final/ is the newest unless checkpoints were written after it (a later session).
            last = (int(candidates[-1].name.removeprefix(CHECKPOINT_PREFIX)) if candidates
                    else -1)
            final_steps = _steps_of(final)
            if final_steps is None or final_steps >= last:  # None: damaged, report it
                candidates = [*candidates, final]
        bad: list[tuple[Path, str]] = []
        for folder in reversed(candidates):
            problem = self.problem(folder)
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


def _target_name(partial: str) -> str:
    """``step_N`` of ``.tmp-step_N-PID`` (or ``""`` for a name not of that form)."""
    for prefix in PARTIAL_PREFIXES:
        if partial.startswith(prefix):
            name, _, pid = partial.removeprefix(prefix).rpartition("-")
            return name if pid.isdigit() else ""
    return ""


def _swap_in(new: Path, folder: Path) -> None:
    """Rename the complete folder ``new`` to ``folder``; an existing ``folder`` is renamed
    to ``.old-NAME-PID`` first and deleted last. The parent is flushed after each rename."""
    parent = folder.parent
    if folder.exists():
        old = folder.with_name(f".old-{folder.name}-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        folder.replace(old)  # from here to the next rename: old and new are the copies
        _fsync_dir(parent)
        new.replace(folder)
        _fsync_dir(parent)
        shutil.rmtree(old, ignore_errors=True)
    else:
        new.replace(folder)
        _fsync_dir(parent)


# --- a PPO run -------------------------------------------------------------------------------


@dataclass
class Run:
    """A PPO training run bound to its directory."""

    config: RunConfig
    out: Path
    model: Any = None
    venv: Any = None
    curriculum: Any = None
    track_levels: Any = None  # the learning-progress level sampler of generated tracks
    wall_time: float = 0.0  # s spent in learn(), over all sessions of the run
    history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def directory(self) -> RunDirectory:
        normalized = self.config.train.normalize_obs or self.config.train.normalize_reward
        return RunDirectory(self.out, lambda folder: checkpoint_problem(folder, normalized))

    @property
    def checkpoints_dir(self) -> Path:
        return self.directory.checkpoints_dir

    def checkpoints(self) -> list[Path]:
        """Complete checkpoints, oldest first."""
        return self.directory.checkpoints()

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

    def _fill(self, reason: str) -> Callable[[Path], None]:
        """What a checkpoint folder holds: model, normalization statistics and state."""
        def fill(tmp: Path) -> None:
            self.model.save(str(tmp / "model.zip"))
            if hasattr(self.venv, "obs_rms"):
                self.venv.save(str(tmp / "vecnormalize.pkl"))
            (tmp / "state.json").write_text(json.dumps(self._state(reason), indent=2) + "\n")
        return fill

    def save_checkpoint(self, reason: str = "periodic") -> Path:
        return self.directory.save_checkpoint(self.steps, self._fill(reason),
                                              self.config.train.keep_checkpoints)

    def save_final(self) -> Path:
        from ..policies.export import export_pilot

        folder = self.directory.write(self.directory.final_dir, self._fill("final"))
        vn = folder / "vecnormalize.pkl"
        export_pilot(folder / "model.zip", vn if vn.is_file() else None, self.out / "pilot.npz",
                     meta=self.pilot_meta())
        return folder

    def pilot_meta(self) -> dict[str, Any]:
        return pilot_meta(self.config, self.track_spec(), self.venv.env_method("track_name")[0],
                          int(self.model.num_timesteps), self.out)

    @property
    def steps(self) -> int:
        """Env steps trained so far."""
        return int(self.model.num_timesteps)

    def recover_partial_writes(self) -> list[Path]:
        """See ``RunDirectory.recover_partial_writes``."""
        return self.directory.recover_partial_writes()

    def resume_checkpoint(self) -> tuple[Path, dict[str, Any]]:
        """See ``RunDirectory.resume_checkpoint``."""
        return self.directory.resume_checkpoint()


def _steps_of(folder: Path) -> int | None:
    try:
        return int(json.loads((folder / "state.json").read_text())["num_timesteps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def checkpoint_problem(folder: Path, normalized: bool = True) -> str | None:
    """Why the PPO checkpoint in ``folder`` cannot be resumed from (naming the file), or None.

    Checks without loading the model: ``state.json`` parses with an integer step count,
    ``model.zip`` is a zip whose members pass their CRCs and holds SB3's ``data`` and the
    policy (``policy.pth`` from the sb3 learner, the pickled policy from sbx),
    ``vecnormalize.pkl`` (required when the run normalizes) unpickles to statistics. The
    pickle is the run's own, the same file resume loads anyway.
    """
    problem = _state_problem(folder) or _zip_problem(folder / "model.zip", {"data"},
                                                     json_member="data")
    if problem:
        return problem
    from ..policies.learners import learner_of

    try:
        learner_of(folder / "model.zip")  # SB3's holds policy.pth, SBX's its pickled policy
    except IcarusUserError as exc:
        return f"model.zip is incomplete ({exc})"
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


def student_checkpoint_problem(folder: Path) -> str | None:
    """Why the DAgger checkpoint in ``folder`` cannot be resumed from, or None: ``state.json``
    as for PPO (with the student's observation statistics), ``student.pt`` (torch's zip
    format) and ``pilot.npz`` (a zip holding ``meta``) pass their CRCs."""
    problem = _state_problem(folder, required=("stats", "iteration", "beta"))
    return (problem or _zip_problem(folder / "student.pt", set())
            or _zip_problem(folder / "pilot.npz", {"meta.npy"}))


def _state_problem(folder: Path, required: tuple[str, ...] = ()) -> str | None:
    """``state.json`` parses, with a step count and the ``required`` keys."""
    try:
        state = json.loads((folder / "state.json").read_text())
        steps = state["num_timesteps"]
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
            raise ValueError(f"num_timesteps is {steps!r}, not a step count")
        missing = [key for key in required if key not in state]
        if missing:
            raise KeyError(f"{missing} missing")
    except FileNotFoundError:
        return "state.json is missing"
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"state.json is unreadable ({type(exc).__name__}: {exc})"
    return None


def _zip_problem(path: Path, members: set[str], json_member: str | None = None) -> str | None:
    """``path`` is a zip whose members pass their CRCs and include ``members``."""
    try:
        with zipfile.ZipFile(path) as z:
            broken = z.testzip()
            if broken is not None:
                raise zipfile.BadZipFile(f"CRC mismatch in member {broken!r}")
            missing = members - set(z.namelist())
            if missing:
                raise zipfile.BadZipFile(f"members {sorted(missing)} missing")
            if not z.namelist():
                raise zipfile.BadZipFile("no members")
            if json_member:
                json.loads(z.read(json_member))
    except FileNotFoundError:
        return f"{path.name} is missing"
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        return f"{path.name} is truncated or corrupt ({type(exc).__name__}: {exc})"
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
    _fsync_dir(folder)


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (the renames into and out of it) to disk."""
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
