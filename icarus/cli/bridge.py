"""Bridge commands: sim-server (a MAVLink simulator on loopback) and fly (a pilot over MAVLink)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from ..errors import IcarusUserError
from .app import app, console, err_console
from .options import BACKEND_OPTION_HELP, DRONE_HELP, JsonReport, parse_backend_options


def _triple(text: str, what: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise IcarusUserError(f"{what} {text!r}: give three numbers, roll,pitch,yaw "
                              "(for example 1,1,0.9)")
    return values  # type: ignore[return-value]


def _table(text: str | None) -> list[tuple[float, float]] | None:
    import json

    if text is None:
        return None
    try:
        table = [tuple(float(v) for v in pair) for pair in json.loads(text)]
    except (ValueError, TypeError):
        table = []
    if not table or any(len(pair) != 2 for pair in table):
        raise IcarusUserError(f"--throttle-table {text!r}: give JSON [[throttle, thrust "
                              "fraction], ...], for example [[0.27,0.19],[0.6,0.6]]")
    return table  # type: ignore[return-value]


@app.command("sim-server")
def sim_server(
    backend: Annotated[str, typer.Option(help="The ICARUS backend it wraps.")] = "mujoco",
    drone: Annotated[str, typer.Option(help=DRONE_HELP + " The simulator's own drone.")] = (
        "racer"),
    track: Annotated[str, typer.Option(help="Track name or TOML file of its race.")] = (
        "straight-3"),
    host: Annotated[str, typer.Option(help="Address to listen on (loopback by default).")] = (
        "127.0.0.1"),
    port: Annotated[int, typer.Option(
        help="Its MAVLink UDP port (the competition simulator's: 14560; 0: any free one, "
             "printed).")] = 14560,
    client_port: Annotated[int, typer.Option(
        help="The client port it streams to from boot, unprompted (the official example "
             "listens on 14550; 0: none).")] = 14550,
    strict: Annotated[bool, typer.Option(
        "--strict", help="Read commands as the competition simulator does, independently of "
                         "ICARUS's client: 120 Hz physics, rates rad/s only with type_mask "
                         "flag 16, arming required, SIM_RESET with a 3.5 s settle and a "
                         "countdown, no teleport, everything to the client port.")] = False,
    lockstep: Annotated[bool, typer.Option(
        "--lockstep", help="Advance only when a client steps it (ICARUS's handshake); "
                           "default: real time.")] = False,
    duration: Annotated[float | None, typer.Option(
        help="Stop after this many seconds (default: run until Ctrl-C / SIGTERM).")] = None,
    physics_hz: Annotated[int | None, typer.Option(
        help="Physics rate, Hz (default: 120 with --strict, else 500).")] = None,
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
    camera_hz: Annotated[float, typer.Option(
        help="Camera frames per second on the simulated clock (the competition's: 30).")] = (
        30.0),
    roll_sign: Annotated[int, typer.Option(
        help="Its roll-rate sign relative to FRD (sources disagree: -1 or 1).")] = 1,
    pitch_sign: Annotated[int, typer.Option(help="Its pitch-rate sign (FRD).")] = 1,
    yaw_sign: Annotated[int, typer.Option(help="Its yaw-rate sign (FRD).")] = 1,
    rate_scale: Annotated[str, typer.Option(
        help="Its achieved rate per commanded rate, roll,pitch,yaw.")] = "1,1,1",
    hover_throttle: Annotated[float | None, typer.Option(
        help="Its hover throttle: a power throttle curve through it (default: linear).")] = (
        None),
    throttle_table: Annotated[str | None, typer.Option(
        help="Its throttle curve as JSON [[throttle, thrust fraction], ...].")] = None,
    settle_time: Annotated[float, typer.Option(
        help="--strict: s the race start reads -1 after a reset.")] = 3.5,
    countdown: Annotated[float, typer.Option(
        help="--strict: s the race start is announced ahead of its clock.")] = 1.0,
    mute_after: Annotated[float | None, typer.Option(
        help="Send nothing from this many seconds after the race starts (tests a client's "
             "failsafe).")] = None,
    nan_after: Annotated[float | None, typer.Option(
        help="Send NaN IMU and pose fields from this many seconds after the race starts "
             "(tests a client's failsafe).")] = None,
    log: Annotated[Path | None, typer.Option(
        help="Write the true state at 100 Hz (CSV, ICARUS frames).")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the IMU jitter.")] = 0,
) -> None:
    """A MAVLink simulator on loopback that wraps an ICARUS backend: the competition
    simulator's messages and ports, real time or lockstep (docs/competition.md)."""
    import signal

    from ..bridge.server import ServerConfig, SimServer
    from ..registry import get_backend
    from ..tracks import get_track

    get_backend(backend)
    get_track(track)
    if camera not in ("off", "blank", "render"):
        raise IcarusUserError(f"--camera {camera!r}: use off, blank or render")
    cfg = ServerConfig(backend=backend, drone=drone, track=track, host=host, port=port,
                       client_port=client_port, strict=strict, lockstep=lockstep,
                       duration=duration, physics_hz=physics_hz, imu_hz=imu_hz,
                       imu_jitter=imu_jitter, pose=pose, pose_hz=pose_hz, camera=camera,
                       camera_port=camera_port, camera_hz=camera_hz, roll_sign=roll_sign,
                       pitch_sign=pitch_sign, yaw_sign=yaw_sign,
                       rate_scale=_triple(rate_scale, "--rate-scale"),
                       hover_throttle=hover_throttle, throttle_table=_table(throttle_table),
                       settle_time=settle_time, countdown=countdown, mute_after=mute_after,
                       nan_after=nan_after, log=log, seed=seed)
    server = SimServer(cfg)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: server.stop())
    address = server.address
    mode = ("strict, " if strict else "") + ("lockstep" if lockstep else "real time")
    to = f"; streams to udp:{server.client[0]}:{server.client[1]}" if server.client else ""
    console.print(f"listening on udp:{address[0]}:{address[1]} ({mode}; backend {backend}, "
                  f"drone {drone}, track {track}{to})", highlight=False)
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
    json_out: JsonReport = (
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
    config: Annotated[Path | None, typer.Option(
        help="A config TOML whose [env] drone and backend_options describe the simulator "
             "(what `icarus probe --out` writes); flags given here win.")] = None,
) -> None:
    """Fly a pilot on a MAVLink simulator in real time; print the latency table."""
    from ..bridge.link import parse_address
    from ..bridge.runner import fly as run_fly
    from ..evaluation import write_report

    parse_address(connect, "--connect")
    if json_out is not None and json_out.is_dir():
        raise IcarusUserError(f"--json {json_out} is a directory; give a file name")
    if log is not None and log.suffix != ".csv":
        raise IcarusUserError(f"--log {log}: a flight log is a .csv file")

    def say(line: str) -> None:
        err_console.print(line, highlight=False, markup=False, soft_wrap=True)

    options = parse_backend_options(backend_option)
    if config is not None:
        from ..config import read_config_tables

        env = read_config_tables(config).get("env", {})
        options = {**env.get("backend_options", {}), **options}
        if drone is None and "drone" in env:
            drone = str((config.parent / env["drone"]) if isinstance(env["drone"], str)
                        and env["drone"].endswith(".toml") else env["drone"])
    report = run_fly(connect, policy, track, drone, log, seed, episode_time,
                     options, descent_rate, failsafe_time,
                     allow_pickle, warn=lambda m: say(f"warning: {m}"), say=say)
    print_fly_report(report)
    if json_out is not None:
        write_report(report, json_out)
        console.print(f"report written to {json_out}")


@app.command()
def probe(
    connect: Annotated[str, typer.Option(help="The simulator, udp:HOST:PORT.")],
    out: Annotated[Path | None, typer.Option(
        help="Write the measured backend options here (a config TOML with [env]) and the "
             "drone file beside it (NAME-drone.toml).")] = None,
    drone: Annotated[str, typer.Option(
        help=DRONE_HELP + " The drone the drone file starts from.")] = "racer",
    backend_option: Annotated[
        list[str] | None, typer.Option("--backend-option", help=BACKEND_OPTION_HELP)
    ] = None,
    json_out: JsonReport = None,
) -> None:
    """Race day's first minute: hover and small rate steps on the live simulator; prints
    the axis signs, rate gains and hover throttle it measured (docs/competition.md)."""
    from ..bridge.link import parse_address
    from ..bridge.probe import run_probe
    from ..evaluation import write_report

    parse_address(connect, "--connect")
    if out is not None and out.suffix != ".toml":
        raise IcarusUserError(f"--out {out}: the probe writes a .toml config")
    report = run_probe(connect, drone, parse_backend_options(backend_option), out,
                       say=lambda line: err_console.print(line, highlight=False))
    table = Table("", f"probe of {connect}")
    for name, value in report["table"]:
        table.add_row(name, value)
    console.print(table)
    console.print("backend options: " + ", ".join(
        f"{k}={v}" for k, v in report["backend_options"].items()), highlight=False)
    if out is not None:
        console.print(f"written: {report['config']} and {report['drone_file']} "
                      f"(icarus fly --config {report['config']})", highlight=False)
    if json_out is not None:
        write_report(report, json_out)


def print_fly_report(report: dict[str, Any]) -> None:
    """The table of an ``icarus fly`` report."""
    def ms(d: dict[str, Any]) -> str:
        if d.get("p50") is None:
            return "-"
        return f"p50 {d['p50']:.1f}, p99 {d['p99']:.1f}, max {d['max']:.1f} ms"

    table = Table("", f"{report['policy']} on {report['track']} via {report['connect']}")
    lap = report["lap_time"]
    peer = report.get("gates_passed_peer")
    gates = f"{report['gates_passed']} gates" + ("" if peer is None else
                                                 f", the simulator's gate index {peer}")
    table.add_row("outcome", f"{report['outcome']} ({gates})")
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
    camera = report.get("camera")
    if camera is not None:
        loss = camera["frame_loss"]
        table.add_row("camera frames", f"{camera['frames_detected']} detected, "
                      + ("-" if loss is None else f"{100 * loss:.1f} % lost"))
        table.add_row("frame capture to command", ms(camera["capture_to_command_ms"]))
    if report["failsafe"] is not None:
        table.add_row("failsafe", report["failsafe"]["reason"])
    console.print(table)

