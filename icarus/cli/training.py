"""Training commands: train, sweep, export, plot."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..errors import IcarusUserError
from .app import app, console, err_console
from .options import BACKEND_OPTION_HELP, DRONE_HELP, parse_backend_options
from .tables import print_report


@app.command()
def train(
    backend: Annotated[str | None, typer.Option(help="Physics backend (default: mujoco).")] = None,
    track: Annotated[
        str | None, typer.Option(help="Track name or TOML file (default: straight-3).")
    ] = None,
    steps: Annotated[
        int | None, typer.Option(min=1, help="Total env steps to train (default: 1000000).")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Run directory (default: runs/<track>-seed<seed>).")
    ] = None,
    seed: Annotated[int | None, typer.Option(min=0, help="Seed (default: 0).")] = None,
    num_envs: Annotated[
        int | None, typer.Option(min=1, help="Drones per env (default: 256).")
    ] = None,
    config: Annotated[
        Path | None, typer.Option(help="TOML file with env, train and curriculum tables.")
    ] = None,
    resume: Annotated[
        Path | None, typer.Option(help="Continue the run in this directory from its last "
                                       "checkpoint (steps, optimizer, normalization, stage).")
    ] = None,
    eval_episodes: Annotated[
        int | None, typer.Option(min=0, help="Episodes of the final report (default: 100).")
    ] = None,
    drone: Annotated[str | None, typer.Option(help=DRONE_HELP + " Sets [env] drone.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No progress bar or table.")] = False,
    backend_option: Annotated[
        list[str] | None, typer.Option("--backend-option", help=BACKEND_OPTION_HELP
                                       + " Merged into [env] backend_options.")
    ] = None,
) -> None:
    """Train a pilot (PPO, or DAgger from a teacher with [train] method = "dagger"); the run
    directory gets config, TensorBoard logs, checkpoints, the final model and an
    evaluation report (eval.json)."""
    from ..config import GENERATED, load_run_config
    from ..registry import get_backend
    from ..tracks import get_track
    from ..training import TrainingInterrupted, evaluate_run, load_resume_config
    from ..training import train as run_training

    flags = {"backend": backend, "track": track, "steps": steps, "seed": seed,
             "num_envs": num_envs, "eval_episodes": eval_episodes}
    if resume is not None:
        if out is not None and out.resolve() != resume.resolve():
            raise IcarusUserError(
                f"--resume {resume} continues in its own directory; drop --out {out}"
            )
        out = resume
        run_config = load_resume_config(resume, config, {"drone": drone}, **flags)
    else:
        run_config = load_run_config(config, {"drone": drone}, **flags)
    options = parse_backend_options(backend_option)
    if options:  # key by key over the config's (and a resumed run's) [env] backend_options
        env = run_config.env
        run_config = run_config.model_copy(update={"env": env.model_copy(update={
            "backend_options": {**env.backend_options, **options}})})
    t = run_config.train
    get_backend(t.backend)  # fail fast on names, before building anything
    if t.track != GENERATED:
        get_track(t.track)
    if out is None:
        out = Path("runs") / f"{Path(t.track).stem}-seed{t.seed}"
    try:
        if t.method == "dagger":
            from ..training.distill import distill

            run = distill(run_config, out, resume=resume is not None, quiet=quiet)
        else:
            run = run_training(run_config, out, resume=resume is not None, quiet=quiet)
    except TrainingInterrupted as exc:  # Ctrl-C or SIGTERM: a checkpoint was saved
        err_console.print(str(exc), highlight=False, markup=False, soft_wrap=True)
        raise typer.Exit(exc.exit_code) from None
    if t.eval_episodes > 0:
        report = evaluate_run(run, t.eval_episodes)
        if not quiet:
            print_report(report)
    if not quiet:
        console.print(f"run written to {out} ({run.steps} steps, "
                      f"{run.wall_time:.0f} s of training); pilot: {out / 'pilot.npz'}")



@app.command("sweep")
def sweep_cmd(
    config: Annotated[str, typer.Argument(help="A sweep file (run config + [sweep]), or "
                                              "'show' to print a sweep's results.")],
    directory: Annotated[Path | None, typer.Argument(help="With 'show': the sweep's --out "
                                                          "directory.")] = None,
    trials: Annotated[int, typer.Option(min=1, max=100_000, help="Trials in the study, "
                                        "counted across every worker and machine.")] = 20,
    jobs: Annotated[int, typer.Option(min=1, max=64, help="Worker processes here.")] = 1,
    out: Annotated[Path | None, typer.Option(help="Sweep directory: trial-N run directories "
                                             "and the journal [default: runs/sweep-STUDY].")
                   ] = None,
    storage: Annotated[str | None, typer.Option(help="An Optuna storage URL (postgresql://, "
                                                "mysql://, sqlite:///) instead of the journal "
                                                "file; other machines join with the same URL.")
                       ] = None,
    study: Annotated[str | None, typer.Option(help="Study name [default: [sweep] study].")
                     ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="With 'show': machine-readable.")
                       ] = False,
) -> None:
    """Sweep hyperparameters with Optuna (TPE sampler, median pruner): every trial is a run
    directory; a killed sweep resumes. `icarus sweep show DIR` prints the best trials and the
    parameter importances (docs/training.md, "Sweeps")."""
    from ..training.sweep import load_sweep, run_sweep, summary

    if config == "show":
        if directory is None and storage is None:
            raise IcarusUserError("icarus sweep show DIR: give the sweep's --out directory")
        report = summary(directory or Path("."), storage, study)
        if as_json:
            typer.echo(json.dumps(report, indent=2))
            return
        _print_sweep(report)
        return
    if directory is not None:
        raise IcarusUserError(f"unexpected argument {directory}; the sweep directory is --out")
    path = Path(config)
    if not path.is_file():
        raise IcarusUserError(f"sweep file {path} not found")
    sweep, _ = load_sweep(path)
    out = out or Path("runs") / f"sweep-{study or sweep.study}"
    run_sweep(path, out, trials, jobs, storage, study)
    _print_sweep(summary(out, storage, study or sweep.study))
    console.print(f"sweep in {out}; `icarus sweep show {out}` prints it again, "
                  f"`optuna-dashboard {out / 'journal.log'}` opens it" if storage is None
                  else f"sweep in {out}; study {study or sweep.study} in {storage}")


def _print_sweep(report: dict[str, Any]) -> None:
    from ..evaluation import fmt

    states: dict[str, int] = {}
    for t in report["trials"]:
        states[t["state"]] = states.get(t["state"], 0) + 1
    console.print(f"study {report['study']} ({report['direction']}): "
                  + ", ".join(f"{n} {s.lower()}" for s, n in sorted(states.items())))
    table = Table(title="best trials")
    for name in ("trial", "value", "success", "lap", "parameters", "run"):
        table.add_column(name)
    for t in report["best"]:
        table.add_row(str(t["number"]), fmt(t["value"], ".4g"),
                      fmt(t["success_rate_pct"], ".0f", " %"), fmt(t["avg_lap_time"], ".2f"),
                      ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                for k, v in t["params"].items()), str(t["run_dir"]))
    console.print(table)
    if report["importances"]:
        console.print("parameter importances: " + ", ".join(
            f"{k} {v:.2f}" for k, v in report["importances"].items()))


@app.command("plot")
def plot_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A run directory (TensorBoard logs in it).")],
    out: Annotated[
        Path | None, typer.Option(help="PNG to write [default: RUN_DIR/learning_curves.png].")
    ] = None,
    smoothing: Annotated[
        float, typer.Option(min=0.0, max=0.99, help="EMA weight of the smoothed curves.")
    ] = 0.6,
) -> None:
    """Plot a run's learning curves (success, gates, reward and its components, stages)."""
    from ..plotting import plot_learning_curves

    if out is None:
        if not run_dir.is_dir():
            raise IcarusUserError(f"run directory {run_dir} does not exist")
        out = run_dir / "learning_curves.png"
    plot_learning_curves(run_dir, out, smoothing=smoothing)
    console.print(f"learning curves written to {out}")


@app.command()
def export(
    run: Annotated[Path, typer.Argument(help="A run directory (or a PPO .zip you trained).")],
    format: Annotated[
        str, typer.Option("--format", help="'weights' (.npz, never unpickled) or 'onnx'.")
    ] = "weights",
    out: Annotated[
        Path | None, typer.Option(help="File to write (default: RUN/pilot-export.npz or .onnx).")
    ] = None,
) -> None:
    """Write a trained pilot as a file that loads without running code: weights or ONNX."""
    from ..errors import did_you_mean
    from ..policies.export import export_onnx, export_weights

    writers = {"weights": (export_weights, ".npz"), "onnx": (export_onnx, ".onnx")}
    if format not in writers:
        raise IcarusUserError(f"unknown --format {format!r}{did_you_mean(format, writers)}")
    if not run.exists():
        raise IcarusUserError(f"{run} does not exist; give a run directory of `icarus train`")
    writer, suffix = writers[format]
    if out is None:
        out = (run if run.is_dir() else run.parent) / f"pilot-export{suffix}"
    elif out.suffix != suffix:
        raise IcarusUserError(f"--out {out}: a {format} export is a {suffix} file")
    writer(run, out)
    console.print(f"{format} pilot written to {out}")

