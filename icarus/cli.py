"""The ``icarus`` command line.

User mistakes (unknown names, bad files, invalid values) exit with status 2
and one line on stderr naming the value and the fix; ``--debug`` shows the
traceback instead.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .errors import IcarusUserError

try:  # typer >= 0.20 vendors click; older releases depend on it
    from typer._click.exceptions import ClickException as _ClickException
except ImportError:  # pragma: no cover - depends on the installed typer
    from click.exceptions import ClickException as _ClickException

app = typer.Typer(
    name="icarus",
    help="Drone-racing RL: train, evaluate and inspect pilots on swappable physics backends.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
tracks_app = typer.Typer(help="List built-in tracks, or show one.", invoke_without_command=True)
app.add_typer(tracks_app, name="tracks")
drones_app = typer.Typer(help="List the drone presets, or show one (or a drone file).",
                         invoke_without_command=True)
app.add_typer(drones_app, name="drones")

DRONE_HELP = "Drone: a preset (see `icarus drones`) or a drone TOML file."

console = Console()
err_console = Console(stderr=True)
_state = {"debug": False}


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")] = False,
) -> None:
    _state["debug"] = debug


# --- shared option handling ------------------------------------------------------------


def env_config_from(config_file: Path | None, base: dict[str, Any] | None = None, **flags: Any):
    """EnvConfig from defaults < ``base`` (a run's [env]) < the file's [env] < given flags."""
    from .config import read_config_tables
    from .env import EnvConfig
    from .errors import format_validation_error

    data: dict[str, Any] = dict(base or {})
    if config_file is not None:
        data.update(read_config_tables(config_file).get("env", {}))
    data.update({k: v for k, v in flags.items() if v is not None})
    if isinstance(flags.get("drone"), str):  # --drone FILE: its own errors, without a prefix
        from .drone import PRESETS, resolve_drone

        if flags["drone"] not in PRESETS:
            data["drone"] = resolve_drone(flags["drone"])
    try:
        return EnvConfig.model_validate(data)
    except ValidationError as exc:
        source = f"{config_file} [env]" if config_file else "options"
        raise IcarusUserError(format_validation_error(exc, source)) from None


BACKEND_OPTION_HELP = ("A backend option KEY=VALUE (repeatable; the value is read as JSON "
                       "if it parses, else as text), e.g. address=udp:127.0.0.1:14550.")


def parse_backend_options(pairs: list[str] | None) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> a dict (values as JSON where they parse: true, 16, -1)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise IcarusUserError(f"--backend-option {pair!r}: write KEY=VALUE, for example "
                                  "address=udp:127.0.0.1:14550")
        try:
            out[key.strip()] = json.loads(value)
        except ValueError:
            out[key.strip()] = value
    return out


# --- commands ---------------------------------------------------------------------------


@app.command()
def backends(
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the registered physics backends."""
    from .registry import backend_sources

    sources = backend_sources()
    if as_json:
        typer.echo(json.dumps(sources, indent=2))
        return
    table = Table("backend", "implementation")
    for name, source in sources.items():
        table.add_row(name, source)
    console.print(table)


@tracks_app.callback()
def tracks(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List built-in tracks (N is the gate count, e.g. circle-8)."""
    if ctx.invoked_subcommand is not None:
        return
    from .tracks import builtin_track_help

    entries = builtin_track_help()
    if as_json:
        typer.echo(json.dumps(entries, indent=2))
        return
    table = Table("track", "description")
    for name, text in entries.items():
        table.add_row(name, text)
    console.print(table)
    console.print("Any other NAME is read as a TOML file; see docs/tracks.md.")


def _vec(v: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


@tracks_app.command("show")
def tracks_show(
    name: Annotated[str, typer.Argument(help="Built-in track name or TOML file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
    as_toml: Annotated[bool, typer.Option("--toml", help="Print as a TOML track file.")] = False,
) -> None:
    """Print the gates of a track."""
    from .tracks import get_track

    track = get_track(name)
    if as_json:
        typer.echo(track.model_dump_json(indent=2))
        return
    if as_toml:
        typer.echo(track.to_toml(), nl=False)
        return
    console.print(f"[bold]{track.name}[/bold]: {track.description}")
    console.print(
        f"task {track.task}, {track.num_gates} gates x {track.laps} lap(s), start "
        f"{_vec(track.start_position)} yaw {track.start_yaw:.2f} rad, "
        f"arena {_vec(track.arena_min)} .. {_vec(track.arena_max)}"
    )
    table = Table("#", "x", "y", "z", "yaw (deg)", "pitch (deg)", "roll (deg)", "opening (m)",
                  "frame (m)")
    for i, g in enumerate(track.gates):
        yaw_deg = math.degrees(math.remainder(g.yaw, math.tau))
        table.add_row(str(i), *(f"{v:.2f}" for v in g.position), f"{yaw_deg:.1f}",
                      f"{math.degrees(g.pitch):.1f}", f"{math.degrees(g.roll):.1f}",
                      f"{g.size:.2f}", f"{g.frame_width:.2f}")
    console.print(table)


@tracks_app.command("generate")
def tracks_generate(
    count: Annotated[int, typer.Option(min=1, max=100_000, help="How many tracks.")] = 10,
    seed: Annotated[int, typer.Option(min=0, help="Seed of the first track.")] = 0,
    config: Annotated[
        Path | None, typer.Option(help="Run config whose [tracks.generator] table to use.")
    ] = None,
    level: Annotated[
        int | None, typer.Option(min=0, help="Difficulty level (of [tracks] levels).")
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Write each track here as gen-seedS.toml.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """Generate tracks (seeds SEED .. SEED + COUNT - 1): their features, the generator's
    rejections by reason, and optionally the TOML files."""
    from .config import TracksConfig, read_config_tables
    from .errors import format_validation_error
    from .tracks.generator import GenerationStats, generated_tracks, track_features

    table_data = read_config_tables(config).get("tracks", {}) if config is not None else {}
    try:
        tracks_config = TracksConfig.model_validate(table_data)
    except ValidationError as exc:
        raise IcarusUserError(format_validation_error(exc, f"{config} [tracks]")) from None
    generator = tracks_config.generator
    if level is not None:
        generator = generator.level(level, tracks_config.levels)
    stats = GenerationStats()
    made = generated_tracks(generator, seed, count, stats)
    rows = [{"track": t.name, **track_features(t)} for t in made]
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        for t in made:
            (out / f"{t.name}.toml").write_text(t.to_toml())
    if as_json:
        typer.echo(json.dumps({"tracks": rows, "generation": stats.as_dict()}, indent=2))
        return
    table = Table("track", "gates", "m", "turn°", "leg m", "climb m", "lean°", "gate m",
                  "split-S", title="length, sharpest turn, shortest leg, climb, largest lean, "
                  "smallest opening")
    for r in rows:
        table.add_row(r["track"], f"{r['gates']:.0f}", f"{r['length_m']:.0f}",
                      f"{r['max_turn_deg']:.0f}", f"{r['min_leg_m']:.1f}", f"{r['climb_m']:.1f}",
                      f"{r['max_lean_deg']:.0f}", f"{r['min_gate_size_m']:.2f}",
                      f"{r['split_s']:.0f}")
    console.print(table)
    g = stats.as_dict()
    console.print(f"{g['tracks']} tracks from {g['draws']} draws: rejected "
                  f"{100 * g['rejection_rate']:.1f} % ("
                  + ", ".join(f"{k} {v}" for k, v in g["rejected"].items() if v) + ")"
                  + (f"; files in {out}" if out is not None else ""))


@drones_app.callback()
def drones(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the drone presets with their headline figures and the effects they model."""
    if ctx.invoked_subcommand is not None:
        return
    from .drone import PRESETS

    if as_json:
        typer.echo(json.dumps({name: p.to_dict() for name, p in PRESETS.items()}, indent=2))
        return
    table = Table("drone", "mass (kg)", "thrust/weight", "effects", "description")
    for name, p in PRESETS.items():
        table.add_row(name, f"{p.mass:g}", f"{p.thrust_to_weight:g}",
                      ", ".join(p.effects()) or "ideal", p.description)
    console.print(table)
    console.print("Any other NAME is read as a drone TOML file; see docs/drones.md.")


@drones_app.command("show")
def drones_show(
    name: Annotated[str, typer.Argument(help="Drone preset or drone TOML file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
    as_toml: Annotated[bool, typer.Option("--toml", help="Print as a drone file.")] = False,
) -> None:
    """Print every field of a drone (--toml: a file that loads back unchanged)."""
    from .drone import resolve_drone

    drone = resolve_drone(name)
    if as_json:
        typer.echo(drone.to_json())
        return
    if as_toml:
        typer.echo(drone.to_toml(), nl=False)
        return
    console.print(f"[bold]{escape(drone.name)}[/bold]: {escape(drone.description)}")
    table = Table("field", "value", "meaning")
    for field, info in type(drone).model_fields.items():
        if field in ("name", "description", "source"):
            continue
        table.add_row(field, escape(str(drone.to_dict().get(field, "-"))),
                      escape(info.description or ""))
    console.print(table)
    console.print(f"effects on: {', '.join(drone.effects()) or 'none (ideal)'}")
    if drone.source:
        console.print(f"source: {escape(drone.source)}", highlight=False)


@app.command()
def pilots(
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the shipped pilots: what each was trained on and where it is meant to fly."""
    from .policies.loader import shipped_pilots

    entries = shipped_pilots()
    if as_json:
        typer.echo(json.dumps(entries, indent=2))
        return
    table = Table("pilot", "drone", "track", "trained on", "observation", "intended for")
    for e in entries:
        table.add_row(e["name"], str(e["drone"]), str(e["track"]), str(e["backend"]),
                      e["observation"], ", ".join(map(str, e["intended_for"])))
    console.print(table)
    console.print("Fly one with `icarus eval --policy NAME`.")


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
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the report here.")] = None,
    config: Annotated[Path | None, typer.Option(help="TOML file; its [env] table is used.")] = None,
    drone: Annotated[str | None, typer.Option(help=DRONE_HELP)] = None,
    episode_time: Annotated[float | None, typer.Option(help="Time limit per episode, s.")] = None,
    random_start_gate: Annotated[
        bool | None, typer.Option(help="Start each episode at a random gate.")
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
) -> None:
    """Fly a policy for some episodes and report gates, success, crashes and lap times.

    A trained run flies with the run's own env config (episode time, drone, rates,
    start randomization; not its start_trajectory, a training aid); --config and the
    flags change it, and the report says which.
    With --tracks generated it flies many held-out generated tracks and reports what the
    failed ones share (turns, legs, climbs, leans, gate sizes)."""
    from . import make_env
    from .evaluation import MAX_BATCH, evaluate, summarize, write_report
    from .files import read_toml
    from .policies.loader import check_policy_spec, home_track, load_policy, run_env_table
    from .progress import eval_progress
    from .registry import get_backend
    from .tracks import get_track

    backend_cls = get_backend(backend)  # fail fast on names, before building anything
    check_policy_spec(policy, allow_pickle)
    many = _many_tracks(tracks, count, seed, policy, allow_seed_overlap, quiet)
    if track is None and not many:
        track = home_track(policy) or "straight-3"
    track_obj = many["tracks"][0] if many else get_track(track)
    if many:
        episodes = count
    run_env = run_env_table(policy)
    if drone is None and backend_cls.default_drone and "drone" not in (
            run_env[0] if run_env else {}) and (
            config is None or "drone" not in read_toml(config, "config").get("env", {})):
        drone = backend_cls.default_drone  # a simulator's own airframe, described by its file
    if run_env is not None and "start_trajectory" in run_env[0]:
        # a training aid (episodes that start along a lap), not a condition to fly in
        run_env = ({k: v for k, v in run_env[0].items() if k != "start_trajectory"},
                   run_env[1])
    env_config = env_config_from(
        config, run_env[0] if run_env else None, drone=drone, episode_time=episode_time,
        random_start_gate=random_start_gate, randomize={} if no_randomize else None,
    )
    if from_frames:
        if env_config.observation != "deployable":
            raise IcarusUserError(
                f"--from-frames: {policy} reads the {env_config.observation!r} observation; "
                "frames give the deployable observation's gate corners (a pilot trained with "
                "[env] observation = 'deployable')")
        env_config = env_config.model_copy(update={"camera": env_config.camera.model_copy(
            update={"source": "frames"})})
    given = [f"--{'no-' if v is False else ''}{k.replace('_', '-')}" for k, v in (
        ("drone", drone), ("episode_time", episode_time),
        ("random_start_gate", random_start_gate), ("no_randomize", no_randomize or None),
        ("from_frames", from_frames or None))
        if v is not None]
    env_source = " < ".join(
        ["defaults"] + ([f"{'pilot file' if Path(run_env[1]).suffix == '.npz' else 'run'} "
                      f"{run_env[1]}"] if run_env else [])
        + ([f"--config {config}"] if config else []) + ([" ".join(given)] if given else []))
    warned: set[str] = set()

    def warn_once(message: str) -> None:
        if message not in warned:
            warned.add(message)
            err_console.print(f"warning: {message}", highlight=False, markup=False,
                              soft_wrap=True)
    trained_time = (run_env[0].get("episode_time") if run_env else None)
    if episode_time is not None and trained_time is not None and \
            abs(float(trained_time) - episode_time) > 1e-9:
        warn_once(f"{policy} trained with {float(trained_time):g} s episodes and reads the "
                  f"time fraction of its episode; with --episode-time {episode_time:g} its "
                  "clock runs differently, so it may not fly as it did in training (drop "
                  "--episode-time to fly it with its own)")
    _check_picture_options(plot, video, video_episode, episodes)
    if json_out is not None and json_out.is_dir():
        raise IcarusUserError(f"--json {json_out} is a directory; give a file name")
    batch = min(MAX_BATCH, getattr(backend_cls, "max_envs", None) or MAX_BATCH)
    with eval_progress(episodes, batch, env_config.episode_time,
                       1.0 / env_config.control_hz, disable=quiet) as bar:
        results = evaluate(
            lambda n: make_env(backend, track_obj, num_envs=n, seed=seed, config=env_config),
            lambda env: bar.track_policy(load_policy(policy, env, allow_pickle, warn_once,
                                                     strict)),
            episodes=episodes,
            seed=seed,
            record_paths=plot is not None or video is not None,
            progress=bar.episode_done,
            tracks=many["tracks"] if many else None,
            max_batch=batch,
        )
    report = summarize(
        results,
        {"policy": policy, "backend": backend,
         "track": f"{count} generated tracks" if many else track_obj.name, "seed": seed,
         "drone": env_config.drone_name, "episode_time": env_config.episode_time,
         "env_config": env_source,
         "randomize": env_config.randomize.model_dump(exclude_none=True)},
    )
    best = _load_optimal(optimal, track_obj.name) if optimal is not None else None
    if best is not None:
        from .evaluation import optimal_comparison

        best["comparison"] = report["optimal"] = optimal_comparison(results, best["meta"])
    if many:
        from .evaluation import gate_analysis, per_track, track_analysis
        from .tracks.generator import gate_features, track_features

        ids = [seed + k for k in range(count)]
        report["tracks"] = {k: v for k, v in many.items() if k != "tracks"}
        report["track_analysis"] = track_analysis(
            results, [track_features(t) for t in many["tracks"]], ids)
        report["gate_analysis"] = gate_analysis(
            results, [gate_features(t) for t in many["tracks"]])
        report["per_track"] = per_track(results, ids)
    if json_out is not None:
        write_report(report, json_out)
    if not quiet:
        print_report(report)
        if many:
            print_track_analysis(report)
        if json_out is not None:
            console.print(f"report written to {json_out}")
    if many and plot is not None:
        from .plotting import plot_worst_tracks

        plot_worst_tracks(many["tracks"], results, report, plot, dt=1.0 / env_config.control_hz)
        if not quiet:
            console.print(f"the worst tracks drawn in {plot}")
        plot = None
    if plot is not None or video is not None:
        from .plotting import animate_episode, plot_laps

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
) -> None:
    """Train a pilot (PPO, or DAgger from a teacher with [train] method = "dagger"); the run
    directory gets config, TensorBoard logs, checkpoints, the final model and an
    evaluation report (eval.json)."""
    from .config import GENERATED, load_run_config
    from .registry import get_backend
    from .tracks import get_track
    from .training import TrainingInterrupted, evaluate_run, load_resume_config
    from .training import train as run_training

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
    t = run_config.train
    get_backend(t.backend)  # fail fast on names, before building anything
    if t.track != GENERATED:
        get_track(t.track)
    if out is None:
        out = Path("runs") / f"{Path(t.track).stem}-seed{t.seed}"
    try:
        if t.method == "dagger":
            from .training.distill import distill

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


@app.command("optimal")
def optimal_cmd(
    track: Annotated[str, typer.Option(help="Track name or TOML file.")] = "straight-3",
    drone: Annotated[str, typer.Option(help=DRONE_HELP)] = "racer",
    nodes: Annotated[int, typer.Option(min=2, max=200, help="Intervals per gate segment.")] = 12,
    model: Annotated[str, typer.Option(help="'quadrotor' (rigid body, motor thrusts) or "
                                            "'point_mass'.")] = "quadrotor",
    gate_margin: Annotated[float, typer.Option(min=0.0, help="Keep this far inside each "
                                                              "opening, m.")] = 0.1,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    plot: Annotated[Path | None, typer.Option(help="Draw the optimal path (PNG).")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the trajectory (.npz).")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", help="No table.")] = False,
) -> None:
    """The time-optimal lap of a track for a drone (CasADi + IPOPT): lap time, peak speed,
    thrust and rate use, solve time. docs/optimal.md says what the model includes."""
    from .optimal import plan
    from .tracks import get_track

    if model not in ("quadrotor", "point_mass"):
        raise IcarusUserError(f"--model {model!r}: use 'quadrotor' or 'point_mass'")
    for path, suffix in ((json_out, ".json"), (out, ".npz"), (plot, ".png")):
        if path is not None and path.suffix != suffix:
            raise IcarusUserError(f"{path}: give a {suffix} file")
    track_obj = get_track(track)
    result = plan(track_obj, drone, nodes=nodes, model=model, gate_margin=gate_margin)
    report = result.report()
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(report, indent=2) + "\n")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        result.save(out)
    if plot is not None:
        from .plotting import plot_optimal

        plot_optimal(track_obj, result, plot)
    if not quiet:
        table = Table(title=f"time-optimal lap: {result.track}, {result.drone} ({model})")
        table.add_column("figure")
        table.add_column("value", justify="right")
        table.add_row("lap time", f"{result.lap_time:.3f} s")
        table.add_row("peak speed", f"{result.peak_speed:.1f} m/s")
        if model == "quadrotor":
            table.add_row("max motor thrust / limit", f"{result.max_thrust_use:.2f}")
            table.add_row("max rate command / limit", f"{result.max_rate_use:.2f}")
        table.add_row("solve time", f"{result.solve_time:.1f} s ({result.iterations} "
                                    "iterations)")
        table.add_row("solver", result.status)
        console.print(table)
    if not result.success:
        err_console.print(f"warning: IPOPT did not converge ({result.status}); the figures are "
                          "those of its last iterate", highlight=False)
        raise typer.Exit(1)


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
    from .training.sweep import load_sweep, run_sweep, summary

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
    from .evaluation import fmt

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
    from .plotting import plot_learning_curves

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
    from .errors import did_you_mean
    from .policies.export import export_onnx, export_weights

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


@app.command("check-backend")
def check_backend(
    name: Annotated[str, typer.Argument(help="A registered backend (see `icarus backends`).")],
    only: Annotated[
        list[str] | None, typer.Option("--check", help="Run only this check (repeatable).")
    ] = None,
    parity: Annotated[
        bool, typer.Option("--parity", help="Also compare an open-loop flight with MuJoCo.")
    ] = False,
    drone: Annotated[
        str | None, typer.Option(help=DRONE_HELP + " The backend is built with it and checked "
                                      "against the ICARUS reference model of it (default: the "
                                      "backend's own drone file, else racer).")
    ] = None,
    backend_option: Annotated[
        list[str] | None, typer.Option("--backend-option", help=BACKEND_OPTION_HELP)
    ] = None,
) -> None:
    """Run the conformance suite on a backend: one line per check, exit 1 on any failure
    that the backend does not declare as a known deviation."""
    from .conformance import CHECKS, REQUIRED_CHECKS, run_check
    from .drone import resolve_drone
    from .errors import did_you_mean
    from .registry import get_backend

    cls = get_backend(name)
    options = parse_backend_options(backend_option)
    drone_params = resolve_drone(drone or cls.default_drone or "racer")
    names = list(only or REQUIRED_CHECKS)
    if parity and "parity" not in names:
        names.append("parity")
    for check in names:
        if check not in CHECKS:
            raise IcarusUserError(f"unknown check {check!r}{did_you_mean(check, CHECKS)}")
    failures = known = 0
    for check in names:
        result = run_check(name, check, drone_params, options)
        declared = cls.known_deviations.get(check) if drone is None else None
        if check == "parity" and cls.default_drone and not result.passed:
            # a simulator with an airframe and rate loop of its own is not MuJoCo: parity
            # is a figure to read, not a pass mark
            declared = declared or ("informational: a simulator with its own airframe and "
                                    "rate loop is not expected to match MuJoCo")
        if not result.passed and declared:
            known += 1
        else:
            failures += not result.passed
        mark = "[green]PASS[/green]" if result.passed else "[red]FAIL[/red]"
        detail = f"  ({result.detail})" if result.detail else ""
        if not result.passed and declared:
            detail += f"  (known deviation: {escape(declared)})"
        console.print(f"{mark} {result.name:<14} {result.figure}{detail}", highlight=False,
                      soft_wrap=True)
    passed = len(names) - failures - known
    console.print(f"{passed}/{len(names)} checks passed on backend {name!r} with drone "
                  f"{drone_params.name!r}" + (f", {known} known deviation(s)" if known else ""),
                  highlight=False)
    if failures:
        raise typer.Exit(1)


@app.command()
def sysid(
    out: Annotated[Path, typer.Option(help="The fitted drone file to write (.toml).")],
    backend: Annotated[
        str | None, typer.Option(help="Backend to measure (see `icarus backends`).")
    ] = None,
    drone: Annotated[
        str, typer.Option(help=DRONE_HELP + " The drone the backend is built with: for an "
                               "engine backend the truth, for a simulator only a label.")
    ] = "racer",
    guess: Annotated[
        str | None, typer.Option(help="Where the fit starts (a drone; default: --drone). "
                                      "Mass, inertia and arm are kept from it.")
    ] = None,
    log: Annotated[
        Path | None, typer.Option(help="Fit from a recorded flight log (CSV, docs/sysid.md) "
                                       "instead of flying a backend.")
    ] = None,
    record: Annotated[
        Path | None, typer.Option(help="Also write the flown excitation as a flight log.")
    ] = None,
    physics_hz: Annotated[int, typer.Option(min=50, help="Physics rate of the model, Hz.")] = 500,
    control_hz: Annotated[int, typer.Option(min=1, help="Control rate, Hz.")] = 50,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the report here.")] = None,
    plot: Annotated[Path | None, typer.Option(help="Plot measured vs fitted (PNG).")] = None,
    duration: Annotated[
        float, typer.Option(min=0.2, max=5.0, help="Excitation length, x the default ~70 s.")
    ] = 1.0,
) -> None:
    """Measure a backend's drone through the env API (or a flight log) and fit a drone file."""
    from .drone import resolve_drone
    from .evaluation import write_report
    from .registry import get_backend
    from .sysid import Recording, fit, record_backend

    if (backend is None) == (log is None):
        raise IcarusUserError("give --backend NAME to fly an excitation, or --log FILE.csv "
                              "to fit a recorded flight (one of the two)")
    if out.suffix != ".toml":
        raise IcarusUserError(f"--out {out}: a drone file is a .toml file")
    truth_label = resolve_drone(drone)
    start = resolve_drone(guess) if guess else truth_label
    if physics_hz % control_hz:
        raise IcarusUserError(f"--physics-hz {physics_hz} must be a multiple of --control-hz "
                              f"{control_hz}")
    if log is not None:
        rec = Recording.read_csv(log, physics_hz)
        source = f"log {log}"
    else:
        get_backend(backend)
        console.print(f"flying the excitation on {backend!r} ...", highlight=False)
        rec = record_backend(backend, truth_label, start, physics_hz, control_hz, duration)
        source = f"backend {backend} (drone {truth_label.name})"
        if record is not None:
            rec.write_csv(record)
            console.print(f"flight log written to {record}")
    console.print(f"fitting {rec.valid.sum()} control steps from {source} ...", highlight=False)
    result = fit(rec, start, progress=lambda line: console.print("  " + line, highlight=False))
    table = Table("field", "fitted", "+- 1 std", "guess")
    guess_values = {**{f"{k}": v for k, v in start.to_dict().items()}}
    for name, value in result.values.items():
        base = name.rsplit("_", 1)
        if len(base) == 2 and base[1] in "xyz" and base[0] in guess_values:
            start_value = guess_values[base[0]]["xyz".index(base[1])]
        elif name == "motor_time_constant_down":
            start_value = start.motor_time_constant_falling
        elif name == "thrust_latency":
            start_value = start.thrust_delay
        elif name == "thrust_saturation":
            start_value = 1.0
        else:
            start_value = guess_values.get(name)
        table.add_row(name, f"{value:.5g}", f"{result.std[name]:.2g}", f"{start_value:.5g}")
    console.print(table)
    console.print("residual rms: " + ", ".join(f"{k} {v:.3g}" for k, v in
                                                result.residual_rms.items()), highlight=False)
    out.write_text(result.drone.to_toml())
    console.print(f"fitted drone written to {out} (fly it with --drone {out})")
    if json_out is not None:
        write_report({"source": source, "steps": int(rec.valid.sum()), **result.report()},
                     json_out)
    if plot is not None:
        from .plotting import plot_sysid

        plot_sysid(rec, result, start, plot)
        console.print(f"fit plot written to {plot}")


@app.command()
def bench(
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    plot: Annotated[Path | None, typer.Option(help="Write the scaling plot (PNG).")] = None,
    backend: Annotated[
        list[str] | None, typer.Option(help="Backend to measure (repeatable; default: all).")
    ] = None,
    num_envs: Annotated[
        list[int] | None, typer.Option(help="Drone counts (repeatable; default 1 16 64 256).")
    ] = None,
    sb3: Annotated[bool, typer.Option(help="Also time SB3 PPO end to end.")] = True,
    repeats: Annotated[int, typer.Option(min=1, max=50, help="Timed repeats (median).")] = 3,
    min_time: Annotated[
        float, typer.Option(min=0.01, max=60, help="Seconds per timed repeat.")
    ] = 0.3,
    drone: Annotated[str, typer.Option(help=DRONE_HELP)] = "racer",
    drone_cost: Annotated[
        bool, typer.Option(help="Also time the full drone model (every effect on) against the "
                                "ideal one at 256 envs, side by side.")
    ] = True,
) -> None:
    """Env-steps/s of every backend, batched and per-env, and of SB3 PPO on top."""
    from .bench import NUM_ENVS, plot_scaling, provenance, run_bench, targets
    from .drone import resolve_drone
    from .evaluation import write_report
    from .registry import backend_names, get_backend

    drone_params = resolve_drone(drone)

    names = backend or backend_names()
    for name in names:
        get_backend(name)
    counts = tuple(num_envs or NUM_ENVS)
    if any(n < 1 for n in counts):
        raise IcarusUserError(f"--num-envs must be >= 1, got {list(counts)}")
    report = run_bench(names, counts, sb3=sb3, min_time=min_time, repeats=repeats,
                       drone=drone_params, drone_cost=drone_cost,
                       progress=lambda line: console.print(line, highlight=False))
    report.update(provenance())
    console.print(f"peak memory {report['peak_memory_mb']:.0f} MB")
    from .bench import GYM_PYBULLET_DRONES_REFERENCE as reference

    low, high = reference["env_steps_per_s"]
    console.print(f"reference (not measured here): {reference['what']}: {low:,.0f}-{high:,.0f} "
                  "env-steps/s", highlight=False)
    for what, ratio, target, met in targets(report):
        mark = "[green]met[/green]" if met else "[red]NOT met[/red]"
        console.print(f"{what}: {ratio:.2f}x (target {target:g}x) {mark}", highlight=False)
    if json_out is not None:
        write_report(report, json_out)
        console.print(f"figures written to {json_out}")
    if plot is not None:
        plot_scaling(report, plot)
        console.print(f"scaling plot written to {plot}")


def _load_optimal(path: Path, track_name: str) -> dict[str, Any]:
    """An ``icarus optimal --out`` file: its figures and optimal path, for this track."""
    from .optimal import OptimalResult

    best = OptimalResult.load(path, "--optimal")
    if best.track != track_name:
        raise IcarusUserError(f"--optimal {path} is the optimal lap of {best.track!r}, "
                              f"not of {track_name!r}; solve it with icarus optimal --track")
    return {"meta": best.report(), "position": best.position}


def _many_tracks(tracks: str | None, count: int, seed: int, policy: str,
                 allow_overlap: bool, quiet: bool) -> dict[str, Any] | None:
    """The generated tracks of ``eval --tracks generated``: seeds, the pilot's training
    range (an overlap is refused unless allowed), generator settings and its rejections."""
    if tracks is None:
        return None
    if tracks != "generated":
        raise IcarusUserError(f"--tracks {tracks!r}: the one value is 'generated'")
    from .policies.loader import training_tracks
    from .progress import progress_bar
    from .tracks.generator import GenerationStats, GeneratorConfig, generated_tracks, seed_overlap

    if seed < 0:
        raise IcarusUserError(f"--seed {seed}: track seeds start at 0")
    trained = training_tracks(policy)
    generator = GeneratorConfig.model_validate(trained[1]) if trained else GeneratorConfig()
    if trained is not None:
        overlap = seed_overlap((seed, seed + count), trained[0])
        if overlap and not allow_overlap:
            raise IcarusUserError(
                f"{overlap}: the pilot trained on those tracks; evaluate on held-out seeds "
                f"(--seed {max(trained[0][1], 1_000_000)}) or pass --allow-seed-overlap")
    stats = GenerationStats()
    with progress_bar(count, "generating tracks", disable=quiet) as advance:
        flown = []
        for k in range(count):
            flown += generated_tracks(generator, seed + k, 1, stats)
            advance(1)
    return {"tracks": flown, "source": "generated", "seeds": [seed, seed + count],
            "training_seeds": list(trained[0]) if trained else None,
            "generator": generator.model_dump(), "generation": stats.as_dict()}


def _feature_label(key: str, row: dict[str, Any]) -> str:
    """A feature's table label; a feature grouped by value names its values (columns)."""
    if "values" in row:
        return f"{key} (= {', '.join(f'{v:g}' for v in row['values'])})"
    return key


def _feature_table(title: str, heads: tuple[str, str, str], features: dict[str, Any],
                   spec: str) -> Table:
    """One row per feature of an ``evaluation._by_quartile`` result: its label, the means
    over failed and over ok items, the failure rate per quartile (or per value)."""
    from .evaluation import fmt

    table = Table(title=title)
    for name in (*heads, "Q1", "Q2", "Q3", "Q4"):
        table.add_column(name, justify="left" if name == heads[0] else "right")
    for key, row in features.items():
        table.add_row(_feature_label(key, row), fmt(row["failed_mean"]),
                      fmt(row["completed_mean"]),
                      *(fmt(v, spec) for v in row["failure_pct_by_quartile"]))
    return table


def print_track_analysis(report: dict[str, Any]) -> None:
    """The features failed tracks share, by failure rate per quartile of each feature."""
    analysis, gen = report["track_analysis"], report["tracks"]["generation"]
    console.print(_feature_table(
        "failure rate (%) by quartile of each track feature "
        f"(generator rejected {100 * gen['rejection_rate']:.0f} % of draws)",
        ("feature", "failed mean", "completed mean"), analysis["features"], ".0f"))
    gates = report.get("gate_analysis")
    if gates and gates["attempts"]:
        console.print(_feature_table(
            "loss rate (%) per gate attempt by quartile of each gate feature "
            f"({gates['losses']} of {gates['attempts']} attempts lost, "
            f"{gates['loss_pct']:.1f} %)",
            ("gate feature", "lost mean", "passed mean"), gates["features"], ".1f"))
    if analysis["worst"]:
        console.print("worst tracks: " + ", ".join(
            f"gen-seed{w['track']} ({w['gates_passed']}/{w['gates_to_pass']}, "
            f"{w['crash_cause']})" for w in analysis["worst"][:5]))


def print_report(report: dict[str, Any]) -> None:
    import numpy as np

    from .evaluation import fmt

    m = report["metrics"]
    table = Table(title=f"{report['policy']} on {report['track']} ({report['backend']}), "
                        f"{report['episodes']} episodes, seed {report['seed']}")
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_row("success rate", fmt(m["success_rate_pct"], unit=" %"))
    table.add_row("gates completed", fmt(m["gates_completed_pct"], unit=" %"))
    table.add_row("crash rate", fmt(m["crash_rate_pct"], unit=" %"))
    table.add_row("avg lap time", fmt(m["avg_lap_time"], unit=" s"))
    table.add_row("best lap time", fmt(m["best_lap_time"], unit=" s"))
    table.add_row("avg speed at gates", fmt(m["avg_speed_at_gates"], unit=" m/s"))
    table.add_row("avg episode reward", fmt(m["avg_episode_reward"]))
    for k, pct in enumerate(m["gate_reach_pct"] if "tracks" not in report else []):
        table.add_row(f"  reached gate {k + 1}", fmt(pct, unit=" %"))
    if m["crash_causes"]:
        table.add_row("crash causes", ", ".join(f"{k}: {v}" for k, v in m["crash_causes"].items()))
    best = report.get("optimal")
    if best is not None:
        table.add_row("optimal lap", fmt(best["optimal_lap_time"], ".3f", " s"))
        table.add_row("lap / optimal", fmt(best["lap_ratio"], ".3f"))
        if best["time_lost"]:
            worst = int(np.argmax(best["time_lost"]))
            table.add_row("most time lost", f"segment to gate {worst}: "
                          f"{best['time_lost'][worst]:+.2f} s")
    console.print(table)


@app.command("sim-server")
def sim_server(
    backend: Annotated[str, typer.Option(help="The ICARUS backend it wraps.")] = "mujoco",
    drone: Annotated[str, typer.Option(help=DRONE_HELP + " The simulator's own drone.")] = (
        "racer"),
    track: Annotated[str, typer.Option(help="Track name or TOML file of its race.")] = (
        "straight-3"),
    host: Annotated[str, typer.Option(help="Address to listen on (loopback by default).")] = (
        "127.0.0.1"),
    port: Annotated[int, typer.Option(help="UDP port (0: any free one, printed).")] = 14550,
    lockstep: Annotated[bool, typer.Option(
        "--lockstep", help="Advance only when a client steps it (ICARUS's handshake); "
                           "default: real time.")] = False,
    duration: Annotated[float | None, typer.Option(
        help="Stop after this many seconds (default: run until Ctrl-C / SIGTERM).")] = None,
    physics_hz: Annotated[int, typer.Option(help="Physics rate, Hz.")] = 500,
    imu_hz: Annotated[float, typer.Option(help="HIGHRES_IMU rate, Hz (teams: 18-63).")] = 60.0,
    imu_jitter: Annotated[float, typer.Option(
        help="Each IMU interval is (1 +- U(jitter)) / imu-hz.")] = 0.3,
    pose: Annotated[bool, typer.Option(
        "--pose/--no-pose", help="Stream ATTITUDE, LOCAL_POSITION_NED and ODOMETRY (round 1; "
                                 "round 2 does not).")] = True,
    pose_hz: Annotated[float, typer.Option(help="Rate of the pose messages, Hz.")] = 120.0,
    camera: Annotated[str, typer.Option(
        help="Camera stream on --camera-port: off, blank or render (gate frames drawn).")] = (
        "off"),
    camera_port: Annotated[int, typer.Option(help="UDP port of the camera stream.")] = 5600,
    roll_sign: Annotated[int, typer.Option(
        help="Roll-rate sign of commands relative to FRD (teams report -1).")] = -1,
    mute_after: Annotated[float | None, typer.Option(
        help="Send nothing from this many seconds after the race starts (tests a client's "
             "failsafe).")] = None,
    log: Annotated[Path | None, typer.Option(
        help="Write the true state at 100 Hz (CSV, ICARUS frames).")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the IMU jitter.")] = 0,
) -> None:
    """A MAVLink simulator on loopback that wraps an ICARUS backend: the competition
    simulator's messages, real time or lockstep (docs/competition.md)."""
    import signal

    from .bridge.server import ServerConfig, SimServer
    from .registry import get_backend
    from .tracks import get_track

    get_backend(backend)
    get_track(track)
    if camera not in ("off", "blank", "render"):
        raise IcarusUserError(f"--camera {camera!r}: use off, blank or render")
    cfg = ServerConfig(backend=backend, drone=drone, track=track, host=host, port=port,
                       lockstep=lockstep, duration=duration, physics_hz=physics_hz,
                       imu_hz=imu_hz, imu_jitter=imu_jitter, pose=pose, pose_hz=pose_hz,
                       camera=camera, camera_port=camera_port, roll_sign=roll_sign,
                       mute_after=mute_after, log=log, seed=seed)
    server = SimServer(cfg)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    address = server.address
    mode = "lockstep" if lockstep else "real time"
    console.print(f"listening on udp:{address[0]}:{address[1]} ({mode}; backend {backend}, "
                  f"drone {drone}, track {track})", highlight=False)
    sys.stdout.flush()
    server.serve()
    console.print(f"stopped after {server.commands} commands"
                  + (f", {server.overruns} ticks behind real time" if server.overruns else ""),
                  highlight=False)


@app.command()
def fly(
    connect: Annotated[str, typer.Option(help="The simulator, udp:HOST:PORT.")],
    policy: Annotated[str, typer.Option(
        help="'scripted', a shipped pilot (`icarus pilots`) or a run directory.")] = "scripted",
    track: Annotated[str | None, typer.Option(
        help="Track name or file (default: the pilot's course, else straight-3); the "
             "simulator's course.")] = None,
    drone: Annotated[str | None, typer.Option(
        help=DRONE_HELP + " The drone file that describes the simulator (default: the "
                          "pilot's).")] = None,
    log: Annotated[Path | None, typer.Option(
        help="Write the flight log (CSV): `icarus sysid --log` fits from it.")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the report here.")] = (
        None),
    seed: Annotated[int, typer.Option(help="Seed of the env.")] = 0,
    episode_time: Annotated[float | None, typer.Option(help="Time limit, s.")] = None,
    descent_rate: Annotated[float, typer.Option(min=0.1, max=10.0,
                                                help="Failsafe descent, m/s.")] = 1.0,
    failsafe_time: Annotated[float, typer.Option(min=0.0, max=600.0,
                                                 help="Failsafe duration, s.")] = 2.0,
    backend_option: Annotated[
        list[str] | None, typer.Option("--backend-option", help=BACKEND_OPTION_HELP)
    ] = None,
    allow_pickle: Annotated[bool, typer.Option(
        "--allow-pickle", help="Load a stable-baselines3 .zip model (a pickle).")] = False,
) -> None:
    """Fly a pilot on a MAVLink simulator in real time; print the latency table."""
    from .bridge.link import parse_address
    from .bridge.runner import fly as run_fly
    from .evaluation import write_report

    parse_address(connect, "--connect")
    if json_out is not None and json_out.is_dir():
        raise IcarusUserError(f"--json {json_out} is a directory; give a file name")
    if log is not None and log.suffix != ".csv":
        raise IcarusUserError(f"--log {log}: a flight log is a .csv file")

    def say(line: str) -> None:
        err_console.print(line, highlight=False, markup=False, soft_wrap=True)

    report = run_fly(connect, policy, track, drone, log, seed, episode_time,
                     parse_backend_options(backend_option), descent_rate, failsafe_time,
                     allow_pickle, warn=lambda m: say(f"warning: {m}"), say=say)
    print_fly_report(report)
    if json_out is not None:
        write_report(report, json_out)
        console.print(f"report written to {json_out}")


def print_fly_report(report: dict[str, Any]) -> None:
    """The table of an ``icarus fly`` report."""
    def ms(d: dict[str, Any]) -> str:
        if d.get("p50") is None:
            return "-"
        return f"p50 {d['p50']:.1f}, p99 {d['p99']:.1f}, max {d['max']:.1f} ms"

    table = Table("", f"{report['policy']} on {report['track']} via {report['connect']}")
    lap = report["lap_time"]
    table.add_row("outcome", f"{report['outcome']} ({report['gates_passed']} gates)")
    table.add_row("lap time", "-" if lap is None else f"{lap:.3f} s")
    table.add_row("deadline misses", f"{report['deadline_misses']} of {report['steps']} "
                                     f"steps at {report['control_hz']} Hz")
    table.add_row("command latency", ms(report["latency_ms"]))
    table.add_row("  pilot (observation to command)", ms(report["compute_ms"]))
    table.add_row("  round trip (TIMESYNC)", ms(report["round_trip_ms"]))
    imu = report["imu"]
    table.add_row("IMU", "-" if imu["rate_hz"] is None else
                  f"{imu['rate_hz']:.1f} Hz, interval {ms(imu['interval_ms'])}, "
                  f"std {imu['interval_std_ms']:.1f} ms")
    table.add_row("contacts", f"{report['contact_episodes']} ({report['collision_samples']} "
                              "COLLISION samples)")
    if report["failsafe"] is not None:
        table.add_row("failsafe", report["failsafe"]["reason"])
    console.print(table)


def main() -> None:
    """Entry point: run the app, turning user errors into one line and exit status 2."""
    debug = "--debug" in sys.argv[1:]
    try:
        rc = app(standalone_mode=False)  # returns the code of typer.Exit instead of exiting
    except IcarusUserError as exc:
        if debug:
            raise
        err_console.print(f"[red]error:[/red] {escape(str(exc))}", highlight=False,
                          soft_wrap=True)
        sys.exit(2)
    except typer.Abort:
        err_console.print("aborted")
        sys.exit(130)
    except SystemExit:
        raise
    except _ClickException as exc:  # usage errors (bad option values): click's own message
        exc.show()
        sys.exit(exc.exit_code)
    if isinstance(rc, int) and rc != 0:
        sys.exit(rc)


if __name__ == "__main__":
    main()
