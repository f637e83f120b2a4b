"""Catalog commands: what is installed and shipped (backends, tracks, drones, pilots)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.markup import escape
from rich.table import Table

from ..errors import IcarusUserError
from .app import app, console
from .options import AsJson

tracks_app = typer.Typer(help="List built-in tracks, or show one.", invoke_without_command=True)
app.add_typer(tracks_app, name="tracks")
drones_app = typer.Typer(help="List the drone presets, or show one (or a drone file).",
                         invoke_without_command=True)
app.add_typer(drones_app, name="drones")

@app.command()
def backends(
    as_json: AsJson = False,
) -> None:
    """List the registered physics backends."""
    from ..registry import backend_sources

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
    as_json: AsJson = False,
) -> None:
    """List built-in tracks (N is the gate count, e.g. circle-8)."""
    if ctx.invoked_subcommand is not None:
        return
    from ..tracks import builtin_track_help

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
    as_json: AsJson = False,
    as_toml: Annotated[bool, typer.Option("--toml", help="Print as a TOML track file.")] = False,
) -> None:
    """Print the gates of a track."""
    from ..tracks import get_track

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
        Path | None, typer.Option(help="Write each track here as NAME.toml (gen-seedS; "
                                  "gen-DIGEST-seedS for a non-default generator).")
    ] = None,
    as_json: AsJson = False,
) -> None:
    """Generate tracks (seeds SEED .. SEED + COUNT - 1): their features, the generator's
    rejections by reason, and optionally the TOML files."""
    from ..config import TracksConfig, read_config_tables
    from ..errors import format_validation_error
    from ..tracks.generator import GenerationStats, generated_tracks, track_features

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
    as_json: AsJson = False,
) -> None:
    """List the drone presets with their headline figures and the effects they model."""
    if ctx.invoked_subcommand is not None:
        return
    from ..drone import PRESETS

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
    as_json: AsJson = False,
    as_toml: Annotated[bool, typer.Option("--toml", help="Print as a drone file.")] = False,
) -> None:
    """Print every field of a drone (--toml: a file that loads back unchanged)."""
    from ..drone import resolve_drone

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
    as_json: AsJson = False,
) -> None:
    """List the shipped pilots: what each was trained on, where it is meant to fly, its
    episode time and its recorded success on its own course."""
    from ..policies.catalog import PILOT_RECORDS, pilot_catalog

    entries = pilot_catalog()
    if as_json:
        typer.echo(json.dumps(entries, indent=2))
        return
    table = Table("pilot", "drone", "track", "trained on", "observation", "intended for",
                  "episode", "recorded success")
    for e in entries:
        r = e["record"]
        if r is None:
            success = "not recorded"
        else:
            success = f"{r['success_rate_pct']:.0f} % of {r['episodes']}"
            if not e["finishes_a_lap"]:
                success += f" (does not finish a lap; {r['gates_completed_pct']:.0f} % of gates)"
        table.add_row(e["name"], str(e["drone"]), str(e["track"]), str(e["backend"]),
                      e["observation"], ", ".join(map(str, e["intended_for"])),
                      f"{e['episode_time_s']:g} s" + ("" if e["episode_time_from"] == "pilot file"
                                                      else " (default)"), success)
    console.print(table)
    recorded = next((e["record"] for e in entries if e["record"]), None)
    code = "" if recorded is None else f", commit {recorded['commit']}" + (
        "" if recorded["clean"] else " with uncommitted changes")
    console.print(f"Recorded success: each pilot on its own course from the start "
                  f"({PILOT_RECORDS.name}{code}; benchmarks/pilot_records.py). Fly one with "
                  "`icarus eval --policy NAME`.")

