"""``icarus train``: PPO on the batched env, with metrics, checkpoints, resume and a report.

A run directory holds::

    config.toml              the resolved RunConfig (defaults < file < flags)
    tb/                      TensorBoard events and progress.csv (SB3 logger)
    checkpoints/step_N/      model.zip (weights + optimizer), vecnormalize.pkl, state.json
    final/                   the same for the end of training
    pilot.npz                the exported actor + observation statistics (torch-free)
    eval.json                the evaluation report (icarus.evaluation)

Checkpoints are written into a temporary folder, flushed to disk (fsync) and
renamed into place, so a run killed mid-write never leaves a half checkpoint
that ``--resume`` would pick; the newest ``keep_checkpoints`` are kept.
``state.json`` carries the step count, the curriculum's stage and counters and
why it was written (``periodic``, ``interrupt``, ``final``).

Fault tolerance: Ctrl-C (SIGINT) or SIGTERM (a scheduler ending a job) inside
``learn`` saves a checkpoint at the current step and raises
``TrainingInterrupted`` (a ``KeyboardInterrupt``; the CLI prints where it is
and exits with 130 for SIGINT, 143 for SIGTERM). ``--resume`` checks the newest checkpoint's
files before loading (``state.json`` parses, ``model.zip`` passes its CRCs,
``vecnormalize.pkl`` unpickles); a damaged one is reported on stderr, moved
aside to ``checkpoints/.corrupt-step_N`` and the previous one is used.
Leftover ``.tmp-*`` / ``.old-*`` folders of a killed write are removed.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import sys
import time
import zipfile
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from .config import RunConfig
from .drone import resolve_drone
from .errors import IcarusUserError, format_validation_error
from .reward import COMPONENTS

CHECKPOINT_PREFIX = "step_"
PARTIAL_PREFIXES = (".tmp-", ".old-")  # folders of a write in progress (or killed)


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training: a checkpoint was saved at ``checkpoint`` first.

    ``exit_code`` is the shell's convention for the signal: 130 (SIGINT), 143 (SIGTERM)."""

    def __init__(self, checkpoint: Path, steps: int, run_dir: Path,
                 signum: int = signal.SIGINT) -> None:
        self.checkpoint, self.steps, self.run_dir = checkpoint, steps, run_dir
        self.exit_code = 128 + int(signum)
        name = signal.Signals(signum).name
        super().__init__(
            f"interrupted ({name}) at step {steps}: checkpoint saved to {checkpoint}; "
            f"continue with: icarus train --resume {run_dir}"
        )

    def __str__(self) -> str:
        return self.args[0]


# --- callbacks ---------------------------------------------------------------------------


class RaceMetricsCallback(BaseCallback):
    """Log race statistics and every reward component from the episode-end ``info``.

    Per rollout (over the episodes that finished in it): ``race/success_rate``,
    ``race/crash_rate``, ``race/gates_passed_mean``, ``race/avg_speed_at_gates``
    and ``reward/<component>`` (the mean per-episode sum of each component; they
    add up to the mean episode return).
    """

    def __init__(self) -> None:
        super().__init__()
        self._reset()
        self.last: dict[str, float] = {}

    def _reset(self) -> None:
        self.episodes = 0
        self.successes = 0
        self.crashes = 0
        self.gates = 0
        self.speeds: list[float] = []
        self.components = dict.fromkeys(COMPONENTS, 0.0)

    def _on_step(self) -> bool:
        dones = self.locals.get("dones")
        if dones is None or not np.any(dones):
            return True
        infos = self.locals["infos"]
        for i in np.flatnonzero(dones):
            info = infos[i]
            if "gates_passed" not in info:
                continue
            self.episodes += 1
            self.successes += bool(info["success"])
            self.crashes += info["crash_cause"] != "none"
            self.gates += int(info["gates_passed"])
            if info["speed"] is not None:
                self.speeds.append(float(info["speed"]))
            for name, value in info["reward_components"].items():
                self.components[name] += value
        return True

    def _on_rollout_end(self) -> None:
        if self.episodes == 0:
            return
        n = self.episodes
        stats = {
            "race/success_rate": self.successes / n,
            "race/crash_rate": self.crashes / n,
            "race/gates_passed_mean": self.gates / n,
            "race/episodes": float(n),
        }
        # NaN (a gap in TensorBoard) when no gate was passed: a speed of 0 would be a lie.
        stats["race/avg_speed_at_gates"] = float(np.mean(self.speeds)) if self.speeds else np.nan
        for name, total in self.components.items():
            stats[f"reward/{name}"] = total / n
        for key, value in stats.items():
            self.logger.record(key, value)
        self.last = stats
        self._reset()


class ProgressCallback(BaseCallback):
    """A rich progress bar with steps/s and ETA; shows stage and recent success."""

    def __init__(self, total_steps: int, metrics: RaceMetricsCallback,
                 curriculum: Any | None = None) -> None:
        super().__init__()
        self.total_steps = total_steps
        self.metrics = metrics
        self.curriculum = curriculum
        self._progress = None
        self._task = None

    def _on_training_start(self) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("[bold]train[/bold] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]} steps/s"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            transient=False,
        )
        self._progress.start()
        self._task = self._progress.add_task(
            self._description(), total=self.total_steps, completed=self.num_timesteps, rate="-"
        )
        self._t0, self._s0 = time.time(), self.num_timesteps

    def _description(self) -> str:
        parts = []
        if self.curriculum is not None:
            parts.append(f"stage {self.curriculum.stage} {self.curriculum.track}")
        if "race/success_rate" in self.metrics.last:
            parts.append(f"success {100 * self.metrics.last['race/success_rate']:.0f}%")
            parts.append(f"gates {self.metrics.last['race/gates_passed_mean']:.2f}")
        return " ".join(parts) or "-"

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        elapsed = max(time.time() - self._t0, 1e-9)
        rate = (self.num_timesteps - self._s0) / elapsed
        self._progress.update(self._task, completed=self.num_timesteps, rate=f"{rate:,.0f}",
                              description=self._description())

    def _on_training_end(self) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=self.num_timesteps)
            self._progress.stop()


class CheckpointCallback(BaseCallback):
    """Every ``every`` steps, at the start of a rollout (after an update), save a checkpoint."""

    def __init__(self, run: Run) -> None:
        super().__init__()
        self.run = run
        self.next_at = 0

    def _on_training_start(self) -> None:
        every = self.run.config.train.checkpoint_every
        self.next_at = (self.num_timesteps // every + 1) * every

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self.next_at:
            self.run.save_checkpoint()
            every = self.run.config.train.checkpoint_every
            self.next_at = (self.num_timesteps // every + 1) * every

    def _on_step(self) -> bool:
        return True


# --- the run -----------------------------------------------------------------------------


@dataclass
class Run:
    """A training run bound to its directory."""

    config: RunConfig
    out: Path
    model: Any = None
    venv: Any = None
    curriculum: Any = None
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
        from .policies.sb3 import export_pilot

        folder = self.out / "final"
        self._write(folder, "final")
        vn = folder / "vecnormalize.pkl"
        export_pilot(folder / "model.zip", vn if vn.is_file() else None, self.out / "pilot.npz",
                     meta=self.pilot_meta())
        return folder

    def pilot_meta(self) -> dict[str, Any]:
        c = self.config
        return {
            "trained_on": self.venv.env_method("track_name")[0],
            "track": self.track_spec(),
            "backend": c.train.backend,
            "steps": int(self.model.num_timesteps),
            "seed": c.train.seed,
            "drone": c.env.drone_name,
            "drone_params": resolve_drone(c.env.drone).to_dict(),
            "control_hz": c.env.control_hz,
        }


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


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so ``learn`` stops like on Ctrl-C."""


def _raise_terminated(signum, frame) -> None:
    raise _Terminated()


@contextmanager
def _signal_handlers(handlers: dict[int, Any]):
    """Install ``handlers`` (signal -> handler) for the block (main thread only)."""
    try:
        previous = {signum: signal.signal(signum, handler) for signum, handler in
                    handlers.items()}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _sigint_ignored():
    """No second Ctrl-C or SIGTERM while the interrupt checkpoint is being written."""
    return _signal_handlers({signal.SIGINT: signal.SIG_IGN, signal.SIGTERM: signal.SIG_IGN})


def _make_venv(config: RunConfig, track: str):
    from . import make_env
    from .policies.sb3 import RaceVecEnv

    t = config.train
    env = make_env(t.backend, track, num_envs=t.num_envs, seed=t.seed, config=config.env)
    return RaceVecEnv(env)


def _check_recipe(config: RunConfig, track: str) -> None:
    from .track import get_track

    if get_track(track).task == "hover" and config.env.reward.alive <= 0:
        raise IcarusUserError(
            f"track {track!r} is a hover task: hovering earns no progress, so with "
            "[env.reward] alive = 0 nothing pays for staying up; set alive > 0 "
            "(e.g. alive = 2.0, as in configs/hover.toml)"
        )


def prepare_out_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise IcarusUserError(f"--out {out} is a file; give a directory for the run")
    if (out / "config.toml").exists() or (out / "checkpoints").exists():
        raise IcarusUserError(
            f"{out} already holds a training run; continue it with --resume {out}, or "
            "choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)


def load_resume_config(run_dir: Path, config_file: Path | None,
                       env_flags: dict[str, Any] | None = None, **flags: Any) -> RunConfig:
    """The run's saved config, then ``config_file`` and ``flags`` on top (e.g. more steps)."""
    from .config import load_run_config, read_config_tables
    from .files import read_toml

    saved = run_dir / "config.toml"
    if not saved.is_file():
        raise IcarusUserError(
            f"--resume {run_dir}: no config.toml there; point --resume at a run directory "
            "written by `icarus train --out`"
        )
    base = read_toml(saved, "run config")
    if config_file is not None:
        _deep_update(base, read_config_tables(config_file))
    try:
        text = RunConfig.model_validate(base).to_toml()
    except ValidationError as exc:
        source = f"{saved}" + (f" with {config_file}" if config_file else "")
        raise IcarusUserError(format_validation_error(exc, source)) from None
    merged = run_dir / ".resume-config.toml"
    merged.write_text(text)
    try:
        return load_run_config(merged, env_flags, **flags)
    finally:
        merged.unlink(missing_ok=True)


def _deep_update(base: dict[str, Any], extra: dict[str, Any]) -> None:
    """Merge ``extra`` into ``base`` table by table (``[env.reward]`` keeps unset keys)."""
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value


def train(config: RunConfig, out: Path, resume: bool = False, quiet: bool = False,
          callbacks: list[BaseCallback] | None = None) -> Run:
    """Train (or continue, with ``resume``) the run in ``out``; returns the finished run."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    from .curriculum.callback import CurriculumCallback
    from .policies.sb3 import build_ppo, install_schedule

    t, cur = config.train, config.curriculum
    if t.torch_threads:
        torch.set_num_threads(t.torch_threads)
    run = Run(config=config, out=out)
    state: dict[str, Any] = {}
    checkpoint: Path | None = None
    if resume:
        checkpoint, state = run.resume_checkpoint()
        run.wall_time = float(state.get("wall_time", 0.0))
    else:
        prepare_out_dir(out)
    (out / "config.toml").write_text(config.to_toml())

    if cur.enabled:
        curriculum = CurriculumCallback(cur.stage_tracks(t.track), cur.window, cur.threshold,
                                        cur.lr_decay, cur.confirm)
        if state.get("curriculum"):
            curriculum.load_state_dict(state["curriculum"])
        track = curriculum.track
        for stage_track in curriculum.stages:
            _check_recipe(config, stage_track)
    else:
        curriculum = None
        track = t.track
    _check_recipe(config, track)
    run.curriculum = curriculum

    venv = _make_venv(config, track)
    if checkpoint is not None and (checkpoint / "vecnormalize.pkl").is_file():
        venv = VecNormalize.load(str(checkpoint / "vecnormalize.pkl"), venv)
        venv.training = True
    elif t.normalize_obs or t.normalize_reward:
        venv = VecNormalize(venv, norm_obs=t.normalize_obs, norm_reward=t.normalize_reward,
                            clip_obs=t.clip_obs, gamma=t.gamma)
    run.venv = venv

    if checkpoint is not None:
        model = PPO.load(str(checkpoint / "model.zip"), env=venv, device="cpu")
        # load() re-seeds torch and the env with the run's seed; continue with fresh streams
        # instead of replaying the first rollout's noise.
        model.set_random_seed(t.seed + int(model.num_timesteps))
        install_schedule(model, t.learning_rate, t.lr_schedule,
                         curriculum.lr_factor if curriculum else 1.0)
    else:
        model = build_ppo(venv, t)
    run.model = model
    # SB3's CSV writer truncates progress.csv: keep the earlier sessions' rows aside and
    # merge them back in front when this session ends.
    progress, previous = out / "tb" / "progress.csv", out / "tb" / "progress-previous.csv"
    if resume and progress.is_file():
        if previous.is_file():  # a session that died before its merge
            _merge_csv([previous, progress], previous)
        else:
            progress.replace(previous)
    if resume and previous.is_file():
        # Rows logged after the checkpoint (a killed session's lost steps) are redone now.
        _merge_csv([previous], previous, max_steps=int(model.num_timesteps))
    model.set_logger(configure(str(out / "tb"), ["tensorboard", "csv"]))

    metrics = RaceMetricsCallback()
    chain: list[BaseCallback] = [metrics]
    if curriculum is not None:
        chain.append(curriculum)
    chain.append(CheckpointCallback(run))
    if not quiet:
        chain.append(ProgressCallback(t.steps, metrics, curriculum))
    chain += callbacks or []

    remaining = t.steps - int(model.num_timesteps)
    interrupted: Path | None = None
    signum = signal.SIGINT
    try:
        if remaining > 0:
            run._learn_t0 = time.time()
            try:
                with _signal_handlers({signal.SIGTERM: _raise_terminated}):
                    model.learn(total_timesteps=remaining, callback=CallbackList(chain),
                                reset_num_timesteps=not resume, progress_bar=False)
            except KeyboardInterrupt as exc:
                if isinstance(exc, _Terminated):
                    signum = signal.SIGTERM
                # Ctrl-C: keep what was learned. The weights and optimizer are those of the
                # last update; the steps of a rollout in progress count as done.
                with _sigint_ignored():
                    for cb in chain:
                        if isinstance(cb, ProgressCallback):
                            cb._on_training_end()
                    interrupted = run.save_checkpoint("interrupt")
            run.wall_time += time.time() - run._learn_t0
            run._learn_t0 = None
    finally:
        model.logger.close()
        if previous.is_file():
            _merge_csv([previous, progress], progress)
            previous.unlink()
    if interrupted is not None:
        raise TrainingInterrupted(interrupted, int(model.num_timesteps), out, signum)
    run.save_final()
    return run


def _merge_csv(parts: list[Path], out: Path, max_steps: int | None = None) -> None:
    """Concatenate CSV files whose headers may differ (union of columns, first seen first).

    With ``max_steps``, rows whose ``time/total_timesteps`` exceeds it are dropped.
    """
    import csv

    rows: list[dict[str, str]] = []
    header: list[str] = []
    for part in parts:
        if not part.is_file():
            continue
        with part.open(newline="") as f:
            reader = csv.DictReader(f)
            header += [k for k in reader.fieldnames or [] if k not in header]
            rows += list(reader)
    if max_steps is not None:
        rows = [r for r in rows if not r.get("time/total_timesteps")
                or int(float(r["time/total_timesteps"])) <= max_steps]
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header, restval="")
        writer.writeheader()
        writer.writerows(rows)
    tmp.replace(out)


def evaluate_run(run: Run, episodes: int, seed: int = 12345) -> dict[str, Any]:
    """Fly the exported pilot on the run's final track and config; write ``eval.json``."""
    from . import make_env
    from .evaluation import evaluate, summarize, write_report
    from .policies.sb3 import NumpyPilot

    c = run.config
    track = run.track_spec()
    pilot_path = run.out / "pilot.npz"
    results = evaluate(
        lambda n: make_env(c.train.backend, track, num_envs=n, seed=seed, config=c.env),
        lambda env: NumpyPilot(pilot_path),
        episodes=episodes,
        seed=seed,
    )
    report = summarize(results, {
        "policy": str(pilot_path), "backend": c.train.backend, "track": track, "seed": seed,
        "drone": c.env.drone_name, "episode_time": c.env.episode_time,
        "train_steps": int(run.model.num_timesteps), "train_wall_time_s": round(run.wall_time, 1),
        "curriculum": run.curriculum.state_dict() if run.curriculum else None,
    })
    write_report(report, run.out / "eval.json")
    return report
