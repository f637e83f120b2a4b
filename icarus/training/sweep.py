"""``icarus sweep``: hyperparameter sweeps on Optuna, one normal run directory per trial.

A sweep file is a run config (``[env]``, ``[train]``, ``[curriculum]``, ``[tracks]``: the
base every trial starts from) plus a ``[sweep]`` table::

    [sweep]
    study = "straight3"          # the study's name in the storage
    metric = "success"           # or "lap_time" (at success >= min_success)
    eval_episodes = 50           # the trial's value: its final evaluation
    eval_every = 100_000         # env steps between pruning evaluations (0: none)
    prune_episodes = 20
    sampler = "tpe"              # or "random"
    pruner = "median"            # or "none"

    [sweep.space]                # dotted keys into the run config
    "train.learning_rate" = { low = 1e-4, high = 1e-3, log = true }
    "train.n_epochs" = { choices = [3, 5, 10] }
    "env.reward.gate_pass" = { low = 5.0, high = 20.0 }
    "train.seed" = { low = 0, high = 999, type = "int" }   # seeds as trials

Storage: a journal file ``DIR/journal.log`` by default (no server; processes on one
machine share it through file locks), or any Optuna storage URL (``--storage
postgresql+psycopg2://user@host/db``: the same command on another machine joins the
study). ``--jobs J`` runs J worker processes here (each with ``cores // J`` torch
threads unless the sweep file sets ``train.torch_threads``: more threads than cores spin
against each other). The study stops taking new trials at
``--trials N`` (completed + pruned + running), counted across every worker and machine.

Trial ``k`` trains in ``DIR/trial-k`` (config, checkpoints, pilot.npz, eval.json: ``icarus
eval --policy DIR/trial-k`` flies it). Pruning: every ``eval_every`` steps the current
policy flies ``prune_episodes`` episodes and the value is reported; the median pruner stops
trials below the median of earlier trials at the same step. Resume: a trial left RUNNING by
a process that died (this host, pid gone; or, on a database storage, a missed heartbeat) is
marked failed and retried with the same parameters, continuing its run directory from its
last checkpoint.
"""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import IcarusUserError, format_validation_error

JOURNAL = "journal.log"
SWEEP_TOML = "sweep.toml"


class ParamSpec(BaseModel):
    """One search dimension: a range (``low``, ``high``, optional ``log``, ``step``,
    ``type`` int or float) or a list of ``choices``."""

    model_config = ConfigDict(extra="forbid")

    low: float | None = None
    high: float | None = None
    log: bool = False
    step: float | None = None
    type: Literal["float", "int"] = "float"
    choices: list[Any] | None = None

    @model_validator(mode="after")
    def _shape(self) -> ParamSpec:
        if self.choices is not None:
            if self.low is not None or self.high is not None:
                raise ValueError("give either choices or low/high, not both")
            if not self.choices:
                raise ValueError("choices must not be empty")
            return self
        if self.low is None or self.high is None:
            raise ValueError("a range needs low and high (or give choices)")
        if not self.low < self.high:
            raise ValueError(f"low ({self.low}) must be below high ({self.high})")
        if self.log and self.low <= 0:
            raise ValueError(f"a log range needs low > 0, got {self.low}")
        return self

    def suggest(self, trial: Any, name: str) -> Any:
        if self.choices is not None:
            return trial.suggest_categorical(name, self.choices)
        if self.type == "int":
            return trial.suggest_int(name, int(self.low), int(self.high), log=self.log,
                                     step=int(self.step or 1))
        return trial.suggest_float(name, self.low, self.high, log=self.log, step=self.step)


class SweepConfig(BaseModel):
    """The ``[sweep]`` table."""

    model_config = ConfigDict(extra="forbid")

    study: str = Field("sweep", description="Study name in the storage.")
    metric: Literal["success", "lap_time"] = Field(
        "success", description="'success' (%, maximized) or 'lap_time' (s, minimized; a "
        "trial under min_success scores episode_time * (2 - success))")
    min_success: float = Field(0.95, ge=0, le=1, description="For lap_time: success needed.")
    eval_episodes: int = Field(50, ge=1, le=10_000, description="Episodes of the final value.")
    eval_every: int = Field(0, ge=0, description="Env steps between pruning evaluations.")
    prune_episodes: int = Field(20, ge=1, le=10_000, description="Episodes per pruning check.")
    eval_seed: int = Field(12345, ge=0, description="Seed of the evaluations.")
    sampler: Literal["tpe", "random"] = "tpe"
    pruner: Literal["median", "none"] = "median"
    sampler_seed: int | None = Field(
        None, description="Seed of the sampler (None: random); each worker offsets it by the "
        "trials already in the study and its process id, so restarts and parallel workers "
        "do not repeat each other's parameters.")
    space: dict[str, ParamSpec] = Field(default_factory=dict)

    @property
    def direction(self) -> str:
        return "maximize" if self.metric == "success" else "minimize"


def load_sweep(path: Path) -> tuple[SweepConfig, dict[str, Any]]:
    """(the [sweep] table, the base run-config tables) of a sweep file; one-line errors."""
    from ..config import TABLES, RunConfig
    from ..files import read_toml

    data = read_toml(Path(path), "sweep config")
    unknown = set(data) - set(TABLES) - {"sweep"}
    if unknown:
        raise IcarusUserError(f"{path}: unknown table(s) {sorted(unknown)}; valid: sweep, "
                              f"{', '.join(TABLES)}")
    try:
        sweep = SweepConfig.model_validate(data.get("sweep", {}))
    except ValidationError as exc:
        raise IcarusUserError(format_validation_error(exc, f"{path} [sweep]")) from None
    if not sweep.space:
        raise IcarusUserError(f"{path}: [sweep.space] is empty; add a parameter, for example "
                              '"train.learning_rate" = { low = 1e-4, high = 1e-3, log = true }')
    base = {k: v for k, v in data.items() if k != "sweep"}
    for key in sweep.space:
        _check_key(base, key, path)
    _build(base, {}, f"{path} (the base config)", RunConfig)
    return sweep, base


def _check_key(base: dict[str, Any], key: str, path: Path) -> None:
    from ..config import TABLES

    table = key.split(".", 1)[0]
    if table not in TABLES or "." not in key:
        raise IcarusUserError(f"{path}: [sweep.space] key {key!r} must start with one of "
                              f"{', '.join(t + '.' for t in TABLES)} (a dotted run-config key)")


def _build(base: dict[str, Any], params: dict[str, Any], source: str, model=None):
    """The RunConfig of ``base`` with the dotted ``params`` set."""
    import copy

    from ..config import RunConfig

    data = copy.deepcopy(base)
    for key, value in params.items():
        *head, last = key.split(".")
        node = data
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    try:
        return (model or RunConfig).model_validate(data)
    except ValidationError as exc:
        raise IcarusUserError(format_validation_error(exc, source)) from None


def storage_of(out: Path, url: str | None, heartbeat: bool = True):
    """The Optuna storage: ``url``, or the journal file in ``out``."""
    import optuna

    if url:
        if url.startswith(("postgresql", "mysql", "sqlite")):
            kwargs = {"heartbeat_interval": 30, "grace_period": 90} if heartbeat and \
                not url.startswith("sqlite") else {}
            try:
                return optuna.storages.RDBStorage(url, **kwargs)
            except Exception as exc:  # noqa: BLE001 - any driver or connection error
                raise IcarusUserError(f"--storage {url}: cannot open it ({type(exc).__name__}: "
                                      f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
        raise IcarusUserError(f"--storage {url}: give a database URL (postgresql://, "
                              "mysql://, sqlite:///...) or leave it out for the journal file")
    from optuna.storages.journal import JournalFileBackend, JournalFileOpenLock

    out.mkdir(parents=True, exist_ok=True)
    path = str(out / JOURNAL)
    return optuna.storages.JournalStorage(JournalFileBackend(path,
                                                             lock_obj=JournalFileOpenLock(path)))


def _sampler(sweep: SweepConfig, offset: int = 0):
    import optuna

    seed = None if sweep.sampler_seed is None else sweep.sampler_seed + offset
    if sweep.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=5)
    return optuna.samplers.RandomSampler(seed=seed)


def _study(sweep: SweepConfig, storage, name: str | None, create: bool = True):
    import optuna

    sampler = _sampler(sweep)
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=2, n_warmup_steps=0)
              if sweep.pruner == "median" else optuna.pruners.NopPruner())
    study_name = name or sweep.study
    if create:
        return optuna.create_study(study_name=study_name, storage=storage,
                                   direction=sweep.direction, sampler=sampler, pruner=pruner,
                                   load_if_exists=True)
    return optuna.load_study(study_name=study_name, storage=storage, sampler=sampler,
                             pruner=pruner)


def _value(metrics: dict[str, Any], sweep: SweepConfig, episode_time: float) -> float:
    success = metrics["success_rate_pct"] / 100.0
    if sweep.metric == "success":
        return 100.0 * success
    lap = metrics.get("avg_lap_time")
    if lap is not None and success >= sweep.min_success:
        return float(lap)
    return episode_time * (2.0 - success)


class _SB3Pilot:
    """The current SB3 policy as an ``evaluate`` pilot (observations normalized as in
    training)."""

    def __init__(self, model: Any, venv: Any) -> None:
        self.model, self.venv = model, venv

    def __call__(self, obs):
        wanted = self.model.observation_space.shape[0]
        if obs.shape[1] < wanted:  # an asymmetric critic's block: the actor ignores it
            obs = np.concatenate([obs, np.zeros((obs.shape[0], wanted - obs.shape[1]),
                                                np.float32)], axis=1)
        if hasattr(self.venv, "normalize_obs"):
            obs = self.venv.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return np.clip(action, -1.0, 1.0)  # a run with an action-bound cost acts in a wider box


def _evaluate(config, pilot_factory, episodes: int, seed: int) -> dict[str, Any]:
    """Metrics of ``episodes`` episodes on the run's track (held-out seeds for generated
    tracks, as ``icarus train``'s own final evaluation)."""
    from .. import make_env
    from ..config import GENERATED
    from ..evaluation import evaluate, summarize

    tracks = None
    track: Any = config.train.track
    if track == GENERATED:
        from ..tracks.generator import held_out_tracks

        tracks = held_out_tracks(config.tracks.generator, config.tracks.seeds, episodes)
        track = tracks[0]
    results = evaluate(lambda n: make_env(config.train.backend, track, num_envs=n, seed=seed,
                                          config=config.env),
                       pilot_factory, episodes=episodes, seed=seed, tracks=tracks)
    return summarize(results, {})["metrics"]


def _prune_callback(trial: Any, config, sweep: SweepConfig):
    import optuna
    from stable_baselines3.common.callbacks import BaseCallback

    class Prune(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.next_at = sweep.eval_every

        def _on_step(self) -> bool:
            if not sweep.eval_every or self.num_timesteps < self.next_at:
                return True
            self.next_at += sweep.eval_every
            metrics = _evaluate(config, lambda env: _SB3Pilot(self.model, self.training_env),
                                sweep.prune_episodes, sweep.eval_seed)
            value = _value(metrics, sweep, config.env.episode_time)
            trial.report(value, int(self.num_timesteps))
            if trial.should_prune():
                raise optuna.TrialPruned(f"pruned at step {self.num_timesteps}: {value:.3g}")
            return True

    return Prune()


def _objective(sweep: SweepConfig, base: dict[str, Any], out: Path, trials: int):
    def objective(trial: Any) -> float:
        import optuna

        from ..policies.pilots import NumpyPilot
        from .loop import train

        if _started(trial.study, before=trial.number) >= trials:
            # another worker took the last trial at the same moment: this one is surplus
            trial.set_user_attr("surplus", True)
            raise optuna.TrialPruned("surplus: the study already has its trials")
        params = {key: spec.suggest(trial, key) for key, spec in sweep.space.items()}
        run_dir = Path(trial.user_attrs.get("run_dir") or out / f"trial-{trial.number}")
        trial.set_user_attr("run_dir", str(run_dir))
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        config = _build(base, params, f"trial {trial.number} {params}")
        resume = (run_dir / "checkpoints").is_dir() and any((run_dir / "checkpoints").iterdir())
        try:
            run = train(config, run_dir, resume=resume, quiet=True,
                        callbacks=[_prune_callback(trial, config, sweep)])
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: a checkpoint was saved; retry later
            _retry(trial.study, trial.params, str(run_dir), trial.number)
            trial.set_user_attr("retried", True)
            raise
        metrics = _evaluate(config, lambda env: NumpyPilot(run.out / "pilot.npz"),
                            sweep.eval_episodes, sweep.eval_seed)
        for key in ("success_rate_pct", "avg_lap_time", "crash_rate_pct"):
            trial.set_user_attr(key, metrics[key])
        return _value(metrics, sweep, config.env.episode_time)

    return objective


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _retry(study: Any, params: dict[str, Any], run_dir: str | None, number: int) -> None:
    study.enqueue_trial(params, user_attrs={"run_dir": run_dir, "retry_of": number},
                        skip_if_exists=False)


def recover_dead_trials(study: Any) -> list[int]:
    """Trials left RUNNING by a dead process of this host: marked FAIL and enqueued again
    with the same parameters and run directory (so the retry resumes its checkpoints)."""
    from optuna.trial import TrialState

    retried = []
    host = socket.gethostname()
    storage = study._storage
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if t.user_attrs.get("host") != host or _alive(int(t.user_attrs.get("pid", -1))):
            continue
        storage.set_trial_user_attr(t._trial_id, "retried", True)
        storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        _retry(study, t.params, t.user_attrs.get("run_dir"), t.number)
        retried.append(t.number)
    return retried


def _started(study: Any, before: int | None = None) -> int:
    """Trials that count towards ``--trials``: finished or running, and failed ones that
    are not being retried (a trial that cannot run must not loop the sweep forever);
    surplus trials never count. ``before``: only trials numbered below it."""
    from optuna.trial import TrialState

    counted = 0
    for t in study.get_trials(deepcopy=False):
        if t.user_attrs.get("surplus") or (before is not None and t.number >= before):
            continue
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING):
            counted += 1
        elif t.state == TrialState.FAIL and not t.user_attrs.get("retried"):
            counted += 1
    return counted


def worker(sweep_file: Path, out: Path, trials: int, storage_url: str | None,
           study_name: str | None, jobs: int = 1) -> None:
    """One worker: take trials until the study has ``trials`` started (across workers)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sweep, base = load_sweep(sweep_file)
    if jobs > 1 and "torch_threads" not in base.get("train", {}) and \
            "train.torch_threads" not in sweep.space:
        # J workers share the cores: torch threads beyond them spin against each other
        base.setdefault("train", {})["torch_threads"] = max(1, (os.cpu_count() or 1) // jobs)
    storage = storage_of(out, storage_url)
    study = _study(sweep, storage, study_name)
    # A restarted or parallel worker must not replay another's draws: offset the seed by
    # the trials already in the study and by this process.
    study.sampler = _sampler(sweep, 1009 * len(study.trials) + os.getpid() % 1009)
    objective = _objective(sweep, base, out, trials)
    while _started(study) < trials:
        study.optimize(objective, n_trials=1, catch=(IcarusUserError,))


def run_sweep(sweep_file: Path, out: Path, trials: int, jobs: int = 1,
              storage_url: str | None = None, study_name: str | None = None) -> Any:
    """Run (or resume, or join) the sweep; returns the study."""
    import multiprocessing as mp
    import shutil

    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sweep, _ = load_sweep(sweep_file)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / SWEEP_TOML).exists():
        shutil.copyfile(sweep_file, out / SWEEP_TOML)
    storage = storage_of(out, storage_url)
    study = _study(sweep, storage, study_name)
    recover_dead_trials(study)
    if jobs <= 1:
        worker(sweep_file, out, trials, storage_url, study_name)
    else:
        ctx = mp.get_context("spawn")
        procs = [ctx.Process(target=worker, args=(sweep_file, out, trials, storage_url,
                                                  study_name, jobs)) for _ in range(jobs)]
        for p in procs:
            p.start()
        for p in procs:
            p.join()
        bad = [p.exitcode for p in procs if p.exitcode]
        if bad:
            raise IcarusUserError(f"{len(bad)} of {jobs} sweep workers failed (exit {bad}); "
                                  "run the same command again to resume")
    return _study(sweep, storage_of(out, storage_url), study_name)


def summary(out: Path, storage_url: str | None = None, study_name: str | None = None
            ) -> dict[str, Any]:
    """Trials (state, value, parameters, run directory), the best, parameter importances."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    if storage_url is None and not (out / JOURNAL).is_file():
        raise IcarusUserError(f"{out}: no {JOURNAL} here; give the sweep's --out directory, "
                              "or --storage URL --study NAME")
    sweep_file = out / SWEEP_TOML
    if study_name is None:
        if sweep_file.is_file():
            study_name = load_sweep(sweep_file)[0].study
        else:
            names = optuna.get_all_study_names(storage_of(out, storage_url, heartbeat=False))
            if len(names) != 1:
                raise IcarusUserError(f"{out}: studies {names}; give --study NAME")
            study_name = names[0]
    study = optuna.load_study(study_name=study_name,
                              storage=storage_of(out, storage_url, heartbeat=False))
    trials = [{"number": t.number, "state": t.state.name, "value": t.value,
               "params": t.params, "run_dir": t.user_attrs.get("run_dir"),
               "retry_of": t.user_attrs.get("retry_of"),
               "success_rate_pct": t.user_attrs.get("success_rate_pct"),
               "avg_lap_time": t.user_attrs.get("avg_lap_time")}
              for t in study.get_trials(deepcopy=False) if not t.user_attrs.get("surplus")]
    done = [t for t in trials if t["state"] == "COMPLETE" and t["value"] is not None
            and math.isfinite(t["value"])]
    reverse = study.direction.name == "MAXIMIZE"
    best = sorted(done, key=lambda t: t["value"], reverse=reverse)
    importances: dict[str, float] = {}
    if len(done) >= 3 and len({tuple(sorted(t["params"].items())) for t in done}) > 1:
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                importances = {k: float(v) for k, v in
                               optuna.importance.get_param_importances(study).items()}
        except (RuntimeError, ValueError):
            importances = {}
    return {"study": study_name, "direction": study.direction.name.lower(),
            "trials": trials, "best": best[:5], "importances": importances}
