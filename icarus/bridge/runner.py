"""``icarus fly``: a pilot flies a MAVLink simulator in real time.

The pilot (``scripted``, a shipped pilot, a run directory: ``load_policy``) sees the
observation the core builds from the ``mavlink`` backend on the wall clock: control at a
fixed rate, each tick placed on the peer's clock (its timestamps, ``PeerLink.peer_now``),
a command that misses its period counted as a deadline miss. What it measures (docs/
competition.md): the command latency (the age of the telemetry the pilot acted on when
its command reaches the peer: the wait for the tick, the pilot's time and the TIMESYNC round
trip for the two transports), the IMU's rate and jitter (by ``time_usec``), collisions.

Failsafe: when the link is lost (telemetry silent for ``telemetry_timeout``, 0.5 s, or a
heartbeat overdue by ``heartbeat_grace``) or the pilot gives a non-finite command, it
levels the drone and descends at ``descent_rate`` (closed loop on the pose while one
arrives, dead reckoning on its own commands when none does) for ``failsafe_time`` s or
until the drone is down, and says why.

A pilot of the deployable observation flies without a pose: the ``mavlink`` backend feeds
it the camera stream's gate corners and the IMU (``icarus.bridge.camera_observer``), and the
report adds the camera's figures (frames detected and lost, the latency budget from a
frame's capture to the first command on it).

The flight log is a ``icarus.sysid.Recording`` (its one CSV writer): ``icarus sysid --log``
fits a drone file to it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import IcarusUserError
from ..state import GRAVITY, quat_to_euler
from .client import LinkLost, PeerLink, link_figures


def _pilot_env(policy: str) -> dict[str, Any]:
    """The env settings the pilot was made for (drone, control rate, observation, episode
    time), from its run or pilot file; nothing for the scripted pilot."""
    from ..policies.loader import pilot_file_meta, run_env_table

    table = run_env_table(policy)
    settings = dict(table[0]) if table else {}
    if policy != "scripted":
        try:
            meta = pilot_file_meta(policy)
        except (IcarusUserError, OSError, KeyError):
            meta = {}
        if "drone" not in settings and (meta.get("drone_params") or meta.get("drone")):
            settings["drone"] = meta.get("drone_params") or meta["drone"]
        if "control_hz" in meta and "control_hz" not in settings:
            settings["control_hz"] = meta["control_hz"]
    return {k: v for k, v in settings.items()
            if k in ("drone", "control_hz", "observation", "episode_time", "camera")}


def failsafe(link: PeerLink, reason: str, descent_rate: float, duration: float,
             say: Callable[[str], None]) -> dict[str, Any]:
    """Level the drone and descend at ``descent_rate`` m/s for ``duration`` s (or until it
    is down); returns what it did."""
    say(f"FAILSAFE: {reason}; levelling and descending at {descent_rate:g} m/s")
    drone, dt = link.drone, link.dt
    pose = link.pose
    roll, pitch = (quat_to_euler(pose.quaternion[None])[0, :2] if pose is not None
                   else np.zeros(2))
    vz = float(pose.velocity[2]) if pose is not None else 0.0
    start = time.monotonic()
    if pose is not None:  # the commands sent since the last pose moved the drone on
        sent = [(t, c) for t, c in link.sent if t > pose.arrival and np.isfinite(c).all()]
        ends = [t for t, _ in sent[1:]] + [start]
        for (t, c), until in zip(sent, ends, strict=True):
            roll += c[1] * (until - t)
            pitch += c[2] * (until - t)
            vz += (c[0] * math.cos(roll) * math.cos(pitch) - GRAVITY) * (until - t)
    commands = 0
    landed = False
    next_tick = start
    while time.monotonic() - start < duration:
        link.poll(max(0.0, next_tick - time.monotonic()))
        now = time.monotonic()
        if now < next_tick:
            continue
        next_tick += dt
        pose = link.pose
        fresh = pose is not None and now - pose.arrival < link.options.telemetry_timeout
        if fresh:
            roll, pitch = quat_to_euler(pose.quaternion[None])[0, :2]
            vz = float(pose.velocity[2])
            if pose.position[2] <= drone.collision_radius:
                landed = True
                break
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        thrust = float(np.clip((GRAVITY + 2.0 * (-descent_rate - vz)) / tilt, 0.0,
                               drone.max_collective_accel))
        rates = np.clip([-4.0 * roll, -4.0 * pitch, 0.0], -np.asarray(drone.max_body_rate),
                        np.asarray(drone.max_body_rate))
        link.command(np.array([thrust, *rates]))
        commands += 1
        if not fresh:  # dead reckoning on what we command
            roll += rates[0] * dt
            pitch += rates[1] * dt
            vz += (thrust * tilt - GRAVITY) * dt
    return {"reason": reason, "commands": commands, "seconds": time.monotonic() - start,
            "landed": landed}


def _await_finish(link: PeerLink, action: np.ndarray, env, seconds: float = 0.5) -> None:
    """The env counted the last gate: hold the pilot's last command up to ``seconds`` for
    the simulator's race status to say so (its word decides)."""
    from ..control import action_to_command

    command = action_to_command(np.asarray(action, dtype=np.float64)[None],
                                env.drone_batch)[0]
    for _ in range(max(1, int(seconds * link.control_hz))):
        if link.finished_race is not None:
            return
        try:
            link.advance(command)
        except LinkLost:
            return


def fly(connect: str, policy: str = "scripted", track: str | None = None,
        drone: str | None = None, log: Path | None = None, seed: int = 0,
        episode_time: float | None = None, backend_options: dict | None = None,
        descent_rate: float = 1.0, failsafe_time: float = 2.0, allow_pickle: bool = False,
        warn: Callable[[str], None] | None = None,
        say: Callable[[str], None] = print) -> dict[str, Any]:
    """Fly ``policy`` once through ``track`` on the simulator at ``connect`` in real time;
    returns the report (``completed``, ``lap_time``, ``deadline_misses``, ``latency_ms``,
    the link's figures and the failsafe, if it fired)."""
    from .. import make_env
    from ..policies.loader import check_policy_spec, home_track, load_policy
    from ..sysid import Recording
    from ..tracks import get_track

    check_policy_spec(policy, allow_pickle)
    settings = _pilot_env(policy)
    pose_free = settings.get("observation") == "deployable"  # camera frames and the IMU
    if pose_free and log is not None:
        raise IcarusUserError(
            f"--log {log}: policy {policy} flies without a pose (the camera stream and the "
            "IMU), and a flight log for `icarus sysid` needs the pose; drop --log")
    track_obj = get_track(track or home_track(policy) or "straight-3")
    if drone is not None:
        settings["drone"] = drone
    if episode_time is not None:
        settings["episode_time"] = episode_time
    options = {**(backend_options or {}), "address": connect}
    options.setdefault("lockstep", False)
    options["race_once"] = True  # one race: a reset after the finish would restart it
    env = make_env("mavlink", track_obj, num_envs=1, seed=seed, start_position_noise=0.0,
                   start_yaw_noise=0.0, backend_options=options, **settings)
    link: PeerLink = env.physics.link
    rows: dict[str, list] = {"velocity": [], "rpy": [], "gyro": [], "force": [], "action": []}

    def record() -> None:
        s = link.state()
        rows["velocity"].append(s.velocity[0])
        rows["rpy"].append(quat_to_euler(s.quaternion)[0])
        rows["gyro"].append(s.angular_velocity[0])
        rows["force"].append(s.specific_force[0])

    reason = None
    info: dict[str, Any] = {}
    outcome = "time limit"
    try:
        pilot = load_policy(policy, env, allow_pickle, warn)
        obs, _ = env.reset(seed=seed)
        record()
        started = time.monotonic()
        for k in range(env.max_steps):
            action = np.asarray(pilot(obs), dtype=np.float64).reshape(1, 4)
            if not np.isfinite(action).all():
                reason = (f"non-finite command from the pilot at step {k}: "
                          f"{np.round(action[0], 3).tolist()}")
                break
            action = np.clip(action, -1.0, 1.0)
            try:
                obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
            except LinkLost as exc:
                reason = exc.reason
                break
            if link.finished_race is not None:  # the simulator's word: the race is done
                outcome = "completed"
                break
            if terminated[0] or truncated[0]:  # the env's own view (advisory for a peer)
                outcome = ("completed" if info["success"][0] else
                           f"crashed ({info['crash_cause'][0]})" if info["crashed"][0]
                           else "time limit")
                if info["success"][0] and link.race is not None:
                    _await_finish(link, action[0], env)
                break
            rows["action"].append(action[0])
            record()
        flown = time.monotonic() - started
        loss = None
        if reason is not None and link.last_telemetry is not None:
            loss = time.monotonic() - link.last_telemetry
        safe = (failsafe(link, reason, descent_rate, failsafe_time, say)
                if reason is not None else None)
        if safe is not None:
            safe["telemetry_age_at_trigger_s"] = loss
            outcome = "failsafe"
    finally:
        env.close()
    steps = len(rows["action"])
    if log is not None and steps:
        rec = Recording(env.config.control_hz, env.config.physics_hz,
                        np.array(rows["action"]), *(np.array(rows[k][:steps + 1]) for k in
                                                    ("velocity", "rpy", "gyro", "force")),
                        np.r_[True, np.zeros(steps, dtype=bool)])
        rec.write_csv(Path(log))
    peer = link.finished_race
    lap_peer = None if peer is None else peer.lap_time
    lap_env = float(info["lap_time"][0]) if info and np.isfinite(info["lap_time"][0]) else None
    # a simulator that sends a race status decides completion; the env's count is advisory
    completed = peer is not None if link.race is not None else outcome == "completed"
    if link.race is not None and outcome == "completed" and peer is None:
        outcome = "not finished (the simulator's race status)"
    figures = link_figures(link.stats)
    stream = getattr(env.physics, "stream", None)
    return {
        "completed": bool(completed),
        "lap_time": lap_peer if lap_peer is not None else lap_env,
        "lap_time_peer": lap_peer,
        "lap_time_env": lap_env,
        "outcome": outcome,
        "gates_passed": int(info["gates_passed"][0]) if info else 0,
        "gates_passed_peer": None if link.race is None else int(link.race.active_gate_index),
        "failsafe": safe,
        **figures,
        "seconds_flown": flown,
        "policy": policy,
        "track": track_obj.name,
        "connect": connect,
        "drone": env.drone.name,
        "control_hz": env.config.control_hz,
        "pose_free": pose_free,
        "camera": None if stream is None else stream.figures(),
        "log": None if log is None or not steps else str(log),
    }
