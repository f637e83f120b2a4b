"""`icarus eval`: fly a pilot for some episodes (or many generated tracks) and report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..errors import IcarusUserError
from .app import app, console, err_console
from .options import BACKEND_OPTION_HELP, DRONE_HELP, JsonReport, parse_backend_options
from .tables import print_report, print_track_analysis


@app.command("eval")
def eval_cmd(
    policy: Annotated[str, typer.Option(help="'scripted', or a trained policy.")] = "scripted",
    backend: Annotated[str, typer.Option(help="Physics backend (see `icarus backends`).")] = (
        "mujoco"
    ),
    track: Annotated[str | None, typer.Option(
        help="Track name or TOML file (default: the course the pilot was trained on, "
             "else straight-3).")] = None,
    episodes: Annotated[int, typer.Option(min=1, max=100_000, help="Episodes to fly.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed of the start-pose noise.")] = 0,
    json_out: JsonReport = None,
    config: Annotated[Path | None, typer.Option(help="TOML file; its [env] table is used.")] = None,
    drone: Annotated[str | None, typer.Option(help=DRONE_HELP)] = None,
    episode_time: Annotated[float | None, typer.Option(help="Time limit per episode, s.")] = None,
    random_start_gate: Annotated[
        bool | None, typer.Option(help="Start each episode at a random gate (default: the "
                                  "track's start, whatever a run trained with).")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No table, only errors.")] = False,
    plot: Annotated[
        Path | None, typer.Option(help="Write a lap plot (PNG): both views, paths by speed.")
    ] = None,
    video: Annotated[
        Path | None, typer.Option(help="Write an animation (GIF) of one episode.")
    ] = None,
    video_episode: Annotated[
        int, typer.Option(min=0, help="Which episode --video shows (0 = the first).")
    ] = 0,
    allow_pickle: Annotated[
        bool,
        typer.Option(
            "--allow-pickle",
            help="Load a stable-baselines3 .zip model. It is a pickle: loading one runs any "
            "code its author put in it. Only for files you trust.",
        ),
    ] = False,
    strict: Annotated[
        bool, typer.Option("--strict", help="Refuse a pilot made for another drone or "
                                            "control rate (default: a warning).")
    ] = False,
    no_randomize: Annotated[
        bool, typer.Option("--no-randomize", help="Fly the nominal drone: no domain "
                                                  "randomization, whatever the run or config.")
    ] = False,
    tracks: Annotated[
        str | None, typer.Option(help="'generated': fly --count generated tracks, one episode "
                                      "each, track seeds --seed .. --seed + count - 1 "
                                      "(replaces --track and --episodes).")
    ] = None,
    count: Annotated[
        int, typer.Option(min=1, max=100_000, help="With --tracks: how many tracks.")
    ] = 1000,
    allow_seed_overlap: Annotated[
        bool, typer.Option("--allow-seed-overlap",
                           help="With --tracks: fly track seeds the pilot trained on.")
    ] = False,
    from_frames: Annotated[
        bool, typer.Option("--from-frames", help="A deployable pilot reads gate corners "
                           "detected in rendered JPEG frames ([env.camera] source = "
                           "'frames'; about 40 ms a frame) instead of the camera model.")
    ] = False,
    optimal: Annotated[
        Path | None, typer.Option(help="An `icarus optimal --out` trajectory (.npz) of this "
                                       "track: report the time lost per segment to it, and "
                                       "overlay it on --plot.")
    ] = None,
    backend_option: Annotated[
        list[str] | None, typer.Option("--backend-option", help=BACKEND_OPTION_HELP
                                       + " Merged into [env] backend_options.")
    ] = None,
) -> None:
    """Fly a policy for some episodes and report gates, success, crashes and lap times.

    A trained run flies with the run's own env config (episode time, drone, rates,
    start randomization; not its start_trajectory or random_start_gate, training aids:
    laps start at the track's start unless --random-start-gate); --config and the
    flags change it, and the report says which (its "start" key: the start mode).
    With --tracks generated it flies many held-out generated tracks and reports what the
    failed ones share (turns, legs, climbs, leans, gate sizes)."""
    from ..evaluation import plan_eval, run_eval, write_report
    from ..progress import eval_progress

    plan = plan_eval(policy, backend, track, episodes, seed, config, drone, episode_time,
                     random_start_gate, no_randomize, tracks, count, allow_seed_overlap,
                     from_frames, optimal, allow_pickle, strict, quiet,
                     backend_options=parse_backend_options(backend_option))
    warned: set[str] = set()

    def warn_once(message: str) -> None:
        if message not in warned:
            warned.add(message)
            err_console.print(f"warning: {message}", highlight=False, markup=False,
                              soft_wrap=True)
    for message in plan.warnings:
        warn_once(message)
    episodes, many, track_obj, best = plan.episodes, plan.many, plan.track, plan.optimal
    _check_picture_options(plot, video, video_episode, episodes)
    if json_out is not None and json_out.is_dir():
        raise IcarusUserError(f"--json {json_out} is a directory; give a file name")
    env_config = plan.env_config
    with eval_progress(episodes, plan.batch, env_config.episode_time,
                       1.0 / env_config.control_hz, disable=quiet) as bar:
        report, results = run_eval(plan, warn_once, record_paths=plot is not None
                                   or video is not None, wrap_policy=bar.track_policy,
                                   progress=bar.episode_done)
    if json_out is not None:
        write_report(report, json_out)
    if not quiet:
        print_report(report)
        if many:
            print_track_analysis(report)
        if json_out is not None:
            console.print(f"report written to {json_out}")
    if many and plot is not None:
        from ..plotting import plot_worst_tracks

        plot_worst_tracks(many["tracks"], results, report, plot, dt=1.0 / env_config.control_hz)
        if not quiet:
            console.print(f"the worst tracks drawn in {plot}")
        plot = None
    if plot is not None or video is not None:
        from ..plotting import animate_episode, plot_laps

        dt = 1.0 / env_config.control_hz
        if plot is not None:
            plot_laps(track_obj, results, report, plot, dt=dt, optimal=best)
            if not quiet:
                console.print(f"lap plot written to {plot}")
        if video is not None:
            flown = many["tracks"][video_episode] if many else track_obj
            animate_episode(flown, results[video_episode], report, video, dt=dt)
            if not quiet:
                console.print(f"animation of episode {video_episode} written to {video}")


def _check_picture_options(plot: Path | None, video: Path | None, video_episode: int,
                           episodes: int) -> None:
    """One-line errors for --plot/--video before any episode is flown."""
    for path, suffix, flag in ((plot, ".png", "--plot"), (video, ".gif", "--video")):
        if path is not None and path.suffix.lower() != suffix:
            hint = " (MP4 needs a system ffmpeg; GIF does not)" if flag == "--video" else ""
            raise IcarusUserError(f"{flag} {path}: write a {suffix} file{hint}")
        if path is not None and path.is_dir():
            raise IcarusUserError(f"{flag} {path} is a directory; give a file name")
    if video_episode >= episodes:
        raise IcarusUserError(
            f"--video-episode {video_episode}: only {episodes} episode(s) are flown "
            f"(0..{episodes - 1})"
        )
