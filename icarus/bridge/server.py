"""``icarus sim-server``: a MAVLink simulator on loopback that wraps any ICARUS backend.

It stands in for the competition simulator (docs/competition.md) so the bridge is tested
end to end without it: it speaks the messages teams measured (HEARTBEAT, HIGHRES_IMU with
NaN pressure and temperature at a jittered rate, TIMESYNC, COLLISION samples while
touching, ACTUATOR_OUTPUT_STATUS, the race-status ENCAPSULATED_DATA; optionally ATTITUDE,
LOCAL_POSITION_NED and ODOMETRY, and a camera stream of blank or rendered frames in the
real chunk format) and takes HEARTBEAT and SET_ATTITUDE_TARGET (body rates, normalized
thrust, the roll-sign quirk). Frames on the wire are NED/FRD.

The drone is an ICARUS env of the wrapped backend with one drone, stepped through the
backend hooks one physics step (a *tick*) at a time, the command held between commands
(zero-order hold, as a flight controller does). It waits at the track's start pose until
the first command after a reset; the race starts then. The ground stops the drone's centre
at z = 0; contact (COLLISION) while within ``collision_radius`` of the ground or crossing a
gate's frame band. Gates are passed with the core's geometry (``icarus.race``).

Two modes: **real time** (ticks on the wall clock; one drone, telemetry to every client
heard in the last 5 s) and **lockstep** (one drone per client address, advanced only by
the handshake of ``icarus.bridge.link``).
"""

from __future__ import annotations

import csv
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import IcarusUserError
from ..race import gate_events
from ..state import GRAVITY, DroneState, euler_to_quat, quat_to_euler, quat_to_rotmat, world_to_body
from .codecs import RACE_STATUS_TYPE, SET_STATE_TYPE, PacketError, RaceStatus, SetState, split_frame
from .link import (
    DENIED_LOCKSTEP,
    DENIED_RATE,
    DENIED_REAL_TIME,
    IMU_ACCEL_GYRO,
    SESSION_COMMAND,
    SIM_RESET_COMMAND,
    MavlinkSocket,
    flip,
    flip_euler,
    flip_quaternion,
    heartbeat,
    mavlink,
)

_NAN21 = [math.nan] + [0.0] * 20  # MAVLink: a NaN first element means "covariance unknown"
_CLIENT_TIMEOUT = 5.0  # s: a real-time client not heard for this long gets no telemetry
_SESSION_TIMEOUT = 60.0  # s: a lockstep session not heard for this long is dropped


@dataclass
class ServerConfig:
    """What ``icarus sim-server`` simulates and sends (SI units, rates in Hz)."""

    backend: str = "mujoco"
    drone: str = "racer"
    track: str = "straight-3"
    host: str = "127.0.0.1"
    port: int = 14550
    lockstep: bool = False
    duration: float | None = None  # s of wall clock; None: until stopped
    physics_hz: int = 500
    imu_hz: float = 60.0
    imu_jitter: float = 0.3  # each IMU interval is (1 +- U(jitter)) / imu_hz
    pose: bool = True  # stream ATTITUDE, LOCAL_POSITION_NED and ODOMETRY (round 1)
    pose_hz: float = 120.0
    actuator_hz: float = 50.0
    race_status_hz: float = 20.0
    camera: Literal["off", "blank", "render"] = "off"
    camera_port: int = 5600
    camera_hz: float = 30.0
    roll_sign: int = -1  # the simulator's roll-rate sign relative to FRD (teams: inverted)
    seed: int = 0
    mute_after: float | None = None  # s of race time: then send nothing (a failsafe test)
    log: Path | None = None  # CSV of the true state at 100 Hz (ICARUS frames)
    reset_delay: float = 0.0  # s the simulator's own reset (SIM_RESET_COMMAND) takes

    def check(self) -> None:
        """One-line errors for values a user gave."""
        if not 0 <= self.port < 65536:
            raise IcarusUserError(f"--port {self.port}: use 1-65535 (0: any free port)")
        if self.physics_hz < 50 or self.physics_hz > 2000:
            raise IcarusUserError(f"--physics-hz {self.physics_hz}: use 50-2000")
        for name in ("imu_hz", "pose_hz", "camera_hz"):
            value = getattr(self, name)
            if not 0 < value <= self.physics_hz:
                raise IcarusUserError(f"--{name.replace('_', '-')} {value}: use a rate above 0 "
                                      f"and at most --physics-hz ({self.physics_hz})")
        if not 0 <= self.imu_jitter < 1:
            raise IcarusUserError(f"--imu-jitter {self.imu_jitter}: use 0 <= jitter < 1")
        if self.roll_sign not in (-1, 1):
            raise IcarusUserError(f"--roll-sign {self.roll_sign}: use 1 or -1")
        if self.duration is not None and self.duration <= 0:
            raise IcarusUserError(f"--duration {self.duration}: give a positive time in s")


class _Every:
    """A stream's schedule on the simulated clock (ns); ``jitter`` draws each interval."""

    def __init__(self, hz: float, rng: np.random.Generator | None = None, jitter: float = 0.0):
        self.period = 1e9 / hz
        self.rng, self.jitter = rng, jitter
        self.next = 0.0

    def due(self, now_ns: int) -> bool:
        if now_ns < self.next:
            return False
        scale = 1.0 + (self.rng.uniform(-self.jitter, self.jitter) if self.jitter else 0.0)
        self.next = max(self.next + self.period * scale, now_ns - self.period)
        return True


class World:
    """One simulated drone and its race on an ICARUS backend, one physics step per tick."""

    def __init__(self, cfg: ServerConfig, seed: int = 0, control_hz: int | None = None):
        from .. import make_env

        self.cfg = cfg
        self.env = make_env(cfg.backend, cfg.track, num_envs=1, seed=seed, drone=cfg.drone,
                            physics_hz=cfg.physics_hz, control_hz=cfg.physics_hz,
                            episode_time=3600.0, start_position_noise=0.0, start_yaw_noise=0.0)
        self.drone = self.env.drone
        self.track = self.env.track_batch
        self.tick_ns = int(round(1e9 / cfg.physics_hz))
        self.period_ticks = cfg.physics_hz // control_hz if control_hz else 1
        self.time_ns = 0
        self.ids = np.array([0])
        self._streams(seed)
        self.messages_sent = 0
        self.command = np.zeros(4)
        self.last_heard = time.monotonic()
        start = DroneState.zeros(1)
        start.position[0] = self.track.start_position[0]
        start.quaternion[:] = euler_to_quat(np.array([[0.0, 0.0, self.track.start_yaw[0]]]))
        self.start = start
        self.race_start_ms = -1
        self.teleport(start, seed)

    def _streams(self, seed: int) -> None:
        cfg = self.cfg
        self.rng = np.random.default_rng(seed)
        self.imu = _Every(cfg.imu_hz, self.rng, cfg.imu_jitter)
        self.pose = _Every(cfg.pose_hz)
        self.actuator = _Every(cfg.actuator_hz)
        self.race_status_every = _Every(cfg.race_status_hz)
        self.heartbeat = _Every(1.0)
        self.timesync = _Every(1.0)
        self.collision = _Every(250.0)
        self.camera = _Every(cfg.camera_hz)
        self._renderer = None  # icarus.render.CourseRenderer, made by the first render
        for stream in (self.imu, self.pose, self.actuator, self.race_status_every,
                       self.heartbeat, self.timesync, self.collision, self.camera):
            stream.next = self.time_ns

    # --- the drone --------------------------------------------------------------------

    def teleport(self, state: DroneState, seed: int | None = None) -> None:
        """Put the drone in ``state`` (ICARUS frames); the race restarts with the next
        command, the noise streams from ``seed``."""
        self.env.physics_reset(self.ids, state)
        self.state = state.copy()
        self.specific_force = world_to_body(quat_to_rotmat(state.quaternion),
                                            np.array([[0.0, 0.0, GRAVITY]]))[0]
        self.waiting = True  # held here until the first command
        self.course_index = 0
        self.finish_ns = -1
        self.last_gate_ns = -1
        self.touching = False
        self.contacts = 0
        if seed is not None:
            self._streams(seed)
        self.race_start_ms = -1

    def set_command(self, command: np.ndarray) -> None:
        """A CTBR command in ICARUS units (thrust m/s^2, FLU rates rad/s); starts the race."""
        self.command = command
        if self.waiting:
            self.waiting = False
            self.race_start_ns = self.time_ns
            self.race_start_ms = self.time_ns // 1_000_000

    def tick(self) -> list:
        """One physics step; returns the telemetry due on the simulated clock."""
        if not self.waiting:
            prev = self.state
            self.env.physics_step(self.command[None])
            state = self.env.physics_state()
            if state.specific_force is not None:
                self.specific_force = state.specific_force[0]
            else:  # the backend reports none: the velocity change, in the body frame
                accel = (state.velocity[0] - prev.velocity[0]) * self.cfg.physics_hz
                self.specific_force = world_to_body(
                    quat_to_rotmat(state.quaternion), (accel + [0.0, 0.0, GRAVITY])[None])[0]
            target = np.array([self.course_index % int(self.track.num_gates[0])])
            passed, frame_hit = gate_events(prev.position, state.position, self.track, target)
            self.time_ns += self.tick_ns
            race_ns = self.time_ns - self.race_start_ns
            if passed[0] and self.finish_ns < 0:
                self.course_index += 1
                self.last_gate_ns = race_ns
                if self.course_index >= int(self.track.course_length[0]):
                    self.finish_ns = race_ns
            if state.position[0, 2] < 0.0:  # the ground holds the centre
                state.position[0, 2] = 0.0
                state.velocity[0] = 0.0
                state.angular_velocity[0] = 0.0
                self.env.physics_reset(self.ids, state)
                self.specific_force = world_to_body(quat_to_rotmat(state.quaternion),
                                                    np.array([[0.0, 0.0, GRAVITY]]))[0]
            touching = bool(frame_hit[0]) or state.position[0, 2] < self.drone.collision_radius
            if touching and not self.touching:
                self.contacts += 1
            self.touching = touching
            self.state = state
        else:
            self.time_ns += self.tick_ns
        return self.timed_messages()

    def advance(self, ticks: int) -> list:
        """``ticks`` physics steps (one control period in lockstep), their telemetry."""
        out = []
        for _ in range(ticks):
            out += self.tick()
        return out

    # --- telemetry --------------------------------------------------------------------

    @property
    def time_usec(self) -> int:
        return self.time_ns // 1000

    def timed_messages(self, lockstep: bool = False) -> list:
        """The streams due now: IMU, collisions, heartbeat; on the wall clock also the pose,
        actuators, race status and TIMESYNC (lockstep replies carry those at the end)."""
        now = self.time_ns
        out = []
        if self.heartbeat.due(now):
            out.append(heartbeat(mavlink.MAV_TYPE_QUADROTOR))
        if self.imu.due(now):
            out.append(self.imu_message())
        if self.touching and self.collision.due(now):
            out.append(mavlink.MAVLink_collision_message(
                mavlink.MAV_COLLISION_SRC_ADSB, self.contacts, mavlink.MAV_COLLISION_ACTION_NONE,
                mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH, 0.0, 0.0, 0.0))
        if not self.cfg.lockstep:
            if self.cfg.pose and self.pose.due(now):
                out += self.pose_messages()
            if self.actuator.due(now):
                out.append(self.actuator_message())
            if self.race_status_every.due(now):
                out.append(self.race_status_message(0))
            if self.timesync.due(now):
                out.append(mavlink.MAVLink_timesync_message(0, now))
        return out

    def imu_message(self):
        acc = flip(self.specific_force)
        gyro = flip(self.state.angular_velocity[0])
        nan = math.nan
        return mavlink.MAVLink_highres_imu_message(
            self.time_usec, *acc, *gyro, 0.0, 0.0, 0.0, nan, nan, nan, nan, IMU_ACCEL_GYRO)

    def pose_messages(self) -> list:
        s = self.state
        position = flip(s.position[0])
        velocity = flip(s.velocity[0])
        q = flip_quaternion(s.quaternion[0])
        rates = flip(s.angular_velocity[0])
        rpy = flip_euler(quat_to_euler(s.quaternion)[0])
        velocity_body = world_to_body(quat_to_rotmat(q[None]), velocity[None])[0]
        ms = self.time_ns // 1_000_000
        return [
            mavlink.MAVLink_attitude_message(ms, *rpy, *rates),
            mavlink.MAVLink_local_position_ned_message(ms, *position, *velocity),
            mavlink.MAVLink_odometry_message(
                self.time_usec, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
                *position, list(q), *velocity_body, *rates, _NAN21, _NAN21),
        ]

    def actuator_message(self):
        dynamics = getattr(self.env, "dynamics", None)
        if dynamics is not None and hasattr(dynamics, "motor_thrust"):
            outputs = dynamics.motor_thrust[0] / np.asarray(dynamics.batch.max_motor_thrust)[0]
        else:
            outputs = np.full(4, self.command[0] / self.drone.max_collective_accel)
        values = [float(v) for v in np.ravel(outputs)[:4]] + [0.0] * 28
        return mavlink.MAVLink_actuator_output_status_message(self.time_usec, 4, values)

    def race_status(self) -> RaceStatus:
        return RaceStatus(self.time_ns // 1_000_000, self.race_start_ms, self.finish_ns,
                          self.course_index, self.last_gate_ns)

    def race_status_message(self, seqnr: int):
        payload = self.race_status().pack()
        return mavlink.MAVLink_encapsulated_data_message(
            seqnr & 0xFFFF, list(payload) + [0] * (253 - len(payload)))

    def reply(self, seqnr: int) -> list:
        """The end of a lockstep period (or of a reset): pose, actuators, race status last."""
        out = self.pose_messages() if self.cfg.pose else []
        out.append(self.actuator_message())
        out.append(self.race_status_message(seqnr))
        return out

    def render(self) -> bytes:
        """A 640x360 JPEG: blank, or the course from the drone's camera (``icarus.render``:
        MuJoCo offscreen, the gates' orange frames on a dark ground)."""
        from ..camera import CameraConfig
        from ..render import CourseRenderer, encode_jpeg

        cam = CameraConfig()
        if self.cfg.camera == "render":
            if self._renderer is None:  # made here: its OpenGL context is this thread's
                self._renderer = CourseRenderer(self.env.track, cam)
            image = self._renderer(self.state.position[0], self.state.quaternion[0])
        else:
            image = np.full((cam.height, cam.width, 3), (10, 10, 14), dtype=np.uint8)
        return encode_jpeg(image, quality=70)


def _command_from(message, drone, roll_sign: int) -> np.ndarray | None:
    """SET_ATTITUDE_TARGET -> ICARUS CTBR (thrust m/s^2, FLU rad/s); None if not finite.
    Rates are rad/s with or without the type_mask flag (RATES_RAD_S_FLAG)."""
    rates = np.array([message.body_roll_rate * roll_sign, message.body_pitch_rate,
                      message.body_yaw_rate])
    if not (np.isfinite(rates).all() and math.isfinite(message.thrust)):
        return None
    limit = np.asarray(drone.max_body_rate)
    rates_flu = np.clip(flip(rates), -limit, limit)
    thrust = float(np.clip(message.thrust, 0.0, 1.0)) * drone.max_collective_accel
    return np.concatenate([[thrust], rates_flu])


def _state_from(packet: SetState) -> DroneState:
    q = flip_quaternion(np.array(packet.quaternion_ned))
    return DroneState(flip(packet.position_ned)[None], (q / np.linalg.norm(q))[None],
                      flip(packet.velocity_ned)[None], flip(packet.rates_frd)[None])


class SimServer:
    """The MAVLink simulator: ``serve()`` runs it until ``stop()`` or the duration."""

    def __init__(self, cfg: ServerConfig):
        cfg.check()
        self.cfg = cfg
        self.sock = MavlinkSocket((cfg.host, cfg.port), system=1, component=1)
        self._stop = threading.Event()
        self.sessions: dict[tuple[str, int], World] = {}
        self.clients: dict[tuple[str, int], float] = {}
        self.world: World | None = None if cfg.lockstep else World(cfg, cfg.seed)
        self.muted = False
        self.commands = 0
        self.overruns = 0  # real time: ticks the loop fell more than 0.1 s behind
        self.frame_id = 0
        self._log_file = None
        self._log = None
        if cfg.log is not None:
            self._log_file = Path(cfg.log).open("w", newline="")
            self._log = csv.writer(self._log_file)
            self._log.writerow(["t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw",
                                "p", "q", "r", "thrust_cmd", "p_cmd", "q_cmd", "r_cmd",
                                "course_index", "muted"])

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.address

    def stop(self) -> None:
        """Ask ``serve`` to return (safe from a signal handler or another thread)."""
        self._stop.set()

    def serve(self) -> None:
        """Run until stopped or for ``cfg.duration`` s of wall clock."""
        end = None if self.cfg.duration is None else time.monotonic() + self.cfg.duration
        try:
            if self.cfg.lockstep:
                while not self._stop.is_set() and (end is None or time.monotonic() < end):
                    for r in self.sock.receive(0.05):
                        self._handle(r.message, r.sender)
                    self._expire()
            else:
                self._serve_real_time(end)
        finally:
            self.close()

    def close(self) -> None:
        self.sock.close()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        for world in [*self.sessions.values(), *([self.world] if self.world else [])]:
            world.env.close()
        self.sessions.clear()

    def _serve_real_time(self, end: float | None) -> None:
        world = self.world
        dt = 1.0 / self.cfg.physics_hz
        log_every = max(1, self.cfg.physics_hz // 100)
        t0 = time.monotonic()
        done = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            due = int((now - t0) / dt)
            if due - done > int(0.1 / dt):  # fell behind: the simulated clock slips
                self.overruns += due - done
                t0 += (due - done) * dt
                due = done
            while done < due:
                messages = world.tick()
                done += 1
                if self.cfg.mute_after is not None and not world.waiting and \
                        (world.time_ns - world.race_start_ns) / 1e9 >= self.cfg.mute_after:
                    self.muted = True
                self._broadcast(messages)
                if self.cfg.camera != "off" and world.camera.due(world.time_ns):
                    self._send_frame(world)
                if self._log is not None and done % log_every == 0:
                    self._write_log(world)
            for r in self.sock.receive(t0 + (done + 1) * dt - time.monotonic()):
                self._handle(r.message, r.sender)

    def _broadcast(self, messages: list) -> None:
        if self.muted or not messages:
            return
        now = time.monotonic()
        for address, heard in list(self.clients.items()):
            if now - heard > _CLIENT_TIMEOUT:
                continue
            for m in messages:
                self.sock.send(m, address)

    def _send_frame(self, world: World) -> None:
        if self.muted:
            return
        jpeg = world.render()
        self.frame_id += 1
        packets = [c.pack() for c in split_frame(self.frame_id, jpeg, world.time_ns)]
        now = time.monotonic()
        for (host, _), heard in list(self.clients.items()):
            if now - heard <= _CLIENT_TIMEOUT:
                for p in packets:
                    for _ in range(2):  # the simulator sends every packet twice
                        self.sock.send_raw(p, (host, self.cfg.camera_port))

    def _write_log(self, world: World) -> None:
        s = world.state
        rpy = quat_to_euler(s.quaternion)[0]
        self._log.writerow([f"{world.time_ns / 1e9:.4f}", *s.position[0], *s.velocity[0], *rpy,
                            *s.angular_velocity[0], *world.command, world.course_index,
                            int(self.muted)])

    def _expire(self) -> None:
        now = time.monotonic()
        for address, world in list(self.sessions.items()):
            if now - world.last_heard > _SESSION_TIMEOUT:
                world.env.close()
                del self.sessions[address]

    def _world_of(self, sender: tuple[str, int]) -> World | None:
        if self.cfg.lockstep:
            world = self.sessions.get(sender)
            if world is not None:
                world.last_heard = time.monotonic()
            return world
        return self.world

    def _send(self, messages: list, address: tuple[str, int]) -> None:
        if self.muted:
            return
        for m in messages:
            self.sock.send(m, address)

    def _handle(self, message, sender: tuple[str, int]) -> None:
        kind = message.get_type()
        now = time.monotonic()
        new_client = now - self.clients.get(sender, -math.inf) > _CLIENT_TIMEOUT
        self.clients[sender] = now
        world = self._world_of(sender)
        if kind == "HEARTBEAT" and (new_client or self.cfg.lockstep):
            # a new client hears us at once (lockstep has no clock of its own to stream on)
            self._send([heartbeat(mavlink.MAV_TYPE_QUADROTOR)], sender)
        elif kind == "COMMAND_LONG":
            self._command(message, sender, world)
        elif kind == "SET_ATTITUDE_TARGET" and world is not None:
            command = _command_from(message, world.drone, self.cfg.roll_sign)
            if command is None:
                return
            self.commands += 1
            world.set_command(command)
            if self.cfg.lockstep:  # exactly one control period, then its telemetry
                out = world.advance(world.period_ticks)
                self._send(out + world.reply(message.time_boot_ms), sender)
        elif kind == "ENCAPSULATED_DATA" and world is not None:
            data = bytes(message.data)
            if data[:1] == bytes([SET_STATE_TYPE]):
                try:
                    packet = SetState.unpack(data)
                except PacketError:
                    return
                # a finished race's last status first: the reset may come before the stream
                # told the client (a client that saw the last gate itself)
                final = [world.race_status_message(0)] if world.finish_ns >= 0 else []
                world.teleport(_state_from(packet), packet.seed)
                self._send([*final, world.imu_message(), *world.reply(packet.request_id)],
                           sender)
            elif data[:1] == bytes([RACE_STATUS_TYPE]):
                pass  # our own kind of packet echoed back: nothing to do
        elif kind == "TIMESYNC" and message.tc1 == 0:
            now_ns = world.time_ns if world is not None else 0
            self._send([mavlink.MAVLink_timesync_message(now_ns, message.ts1)], sender)

    def _command(self, message, sender, world: World | None) -> None:
        ack = mavlink.MAVLink_command_ack_message
        if message.command == SESSION_COMMAND:
            control_hz = int(round(message.param1))
            if control_hz <= 0:  # the client ends its session
                old = self.sessions.pop(sender, None)
                if old is not None:
                    old.env.close()
                return
            wants_lockstep = message.param2 > 0.5
            reason = 0
            if wants_lockstep and not self.cfg.lockstep:
                reason = DENIED_REAL_TIME
            elif self.cfg.lockstep and not wants_lockstep:
                reason = DENIED_LOCKSTEP
            elif self.cfg.lockstep and self.cfg.physics_hz % control_hz:
                reason = DENIED_RATE
            if reason:
                self._send([ack(SESSION_COMMAND, mavlink.MAV_RESULT_DENIED, 0, reason)], sender)
                return
            if self.cfg.lockstep:
                old = self.sessions.pop(sender, None)
                if old is not None:
                    old.env.close()
                self.sessions[sender] = World(self.cfg, int(message.param3), control_hz)
            self._send([ack(SESSION_COMMAND, mavlink.MAV_RESULT_ACCEPTED, 0,
                            self.cfg.physics_hz)], sender)
        elif message.command == SIM_RESET_COMMAND and world is not None:
            if self.cfg.reset_delay > 0 and not self.cfg.lockstep:
                time.sleep(self.cfg.reset_delay)  # the simulator is busy resetting
            world.teleport(world.start)
            self._send([ack(SIM_RESET_COMMAND, mavlink.MAV_RESULT_ACCEPTED)], sender)
        else:
            self._send([ack(message.command, mavlink.MAV_RESULT_UNSUPPORTED)], sender)
