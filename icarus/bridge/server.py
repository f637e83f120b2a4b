"""``icarus sim-server``: a MAVLink simulator on loopback that wraps any ICARUS backend.

It stands in for the competition simulator (docs/competition.md) so the bridge is tested
end to end without it: it speaks the messages teams measured (HEARTBEAT, HIGHRES_IMU with
NaN pressure and temperature at a jittered rate, TIMESYNC, COLLISION samples while
touching, ACTUATOR_OUTPUT_STATUS, the race-status ENCAPSULATED_DATA; optionally ATTITUDE,
LOCAL_POSITION_NED and ODOMETRY, and a camera stream of blank or rendered frames in the
real chunk format) and takes HEARTBEAT, SET_ATTITUDE_TARGET (body rates, normalized
thrust), arming and SIM_RESET. Frames on the wire are NED/FRD. The simulated drone and how
it reads commands (ICARUS's reading, or ``--strict``'s) is ``icarus.bridge.world``.

Ports, as the competition simulator's: it owns its socket (``--port``, 14560) and streams
to the client port (``--client-port``, 14550) from boot, unprompted; without ``--strict``
it also answers any other address it hears from (lockstep: one drone per client address).

Two clocks: **real time** (ticks on the wall clock; one drone) and **lockstep** (advanced
only by the handshake of ``icarus.bridge.link``; 50 Hz commands on 120 Hz physics take the
alternating 2, 2, 3, 2, 3 ticks of ``world.period_ticks``).
"""

from __future__ import annotations

import csv
import math
import threading
import time
from pathlib import Path

from ..state import quat_to_euler
from .camera_sender import FrameSender
from .codecs import SET_STATE_TYPE, PacketError, SetState
from .link import (
    ARM_COMMAND,
    DENIED_BUSY,
    DENIED_LOCKSTEP,
    DENIED_RATE,
    DENIED_REAL_TIME,
    FEATURE_TELEPORT,
    SESSION_COMMAND,
    MavlinkSocket,
    heartbeat,
    mavlink,
)
from .world import ServerConfig, World, state_from

__all__ = ["ServerConfig", "SimServer", "World"]

_CLIENT_TIMEOUT = 5.0  # s: a real-time client not heard for this long gets no telemetry
_SESSION_TIMEOUT = 60.0  # s: a lockstep session not heard for this long is dropped
_MAX_CLIENTS = 16  # addresses remembered (a flood of senders stays bounded)
_MAX_SESSIONS = 4  # lockstep drones at once (each is a backend env)


class SimServer:
    """The MAVLink simulator: ``serve()`` runs it until ``stop()`` or the duration."""

    def __init__(self, cfg: ServerConfig):
        cfg.check()
        self.cfg = cfg
        self.sock = MavlinkSocket((cfg.host, cfg.port), system=1, component=1)
        client_host = cfg.client_host or (cfg.host if cfg.host != "0.0.0.0" else "127.0.0.1")
        self.client = (client_host, cfg.client_port) if cfg.client_port else None
        self._stop = threading.Event()
        self.sessions: dict[tuple[str, int], World] = {}
        self.ended: list[dict] = []  # lockstep: the summary of each session that ended
        self.clients: dict[tuple[str, int], float] = {}
        self.world: World | None = None if cfg.lockstep else World(cfg, cfg.seed)
        self.muted = False
        self.commands = 0
        self.rejected = 0  # messages that could not be handled (malformed fields)
        self.overruns = 0  # real time: ticks the loop fell more than 0.1 s behind
        self.camera: FrameSender | None = None  # real time, --camera blank or render
        self._beacon = 0.0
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
                        self._handle_safely(r.message, r.sender)
                    self._expire()
                    self._lockstep_beacon()
            else:
                self._serve_real_time(end)
        finally:
            self.close()

    @property
    def frame_id(self) -> int:
        """Camera frames sent so far."""
        return 0 if self.camera is None else self.camera.frame_id

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        self.sock.close()
        if self._log_file is not None:
            self._log_file.close()
            self._log_file = None
        for world in [*self.sessions.values(), *([self.world] if self.world else [])]:
            world.env.close()
        self.sessions.clear()

    def _lockstep_beacon(self) -> None:
        """Lockstep has no clock to stream on: a HEARTBEAT to the client port every 0.5 s
        of wall clock, so a listening client finds the server."""
        now = time.monotonic()
        if self.client is not None and now - self._beacon >= 0.5:
            self._beacon = now
            self.sock.send(heartbeat(mavlink.MAV_TYPE_QUADROTOR), self.client)

    def _serve_real_time(self, end: float | None) -> None:
        world = self.world
        dt = 1.0 / self.cfg.physics_hz
        log_every = max(1, self.cfg.physics_hz // 100)
        if self.cfg.camera != "off":
            self.camera = FrameSender(world.env.track, self.cfg.camera, self._send_chunks)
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
                race_time = world.race_seconds()
                if self.cfg.mute_after is not None and race_time is not None \
                        and race_time >= self.cfg.mute_after:
                    self.muted = True
                self._broadcast(messages)
                if self.camera is not None and world.camera.due(world.time_ns) \
                        and not self.muted:  # the capture time is this tick's
                    self.camera.capture(world.state.position[0], world.state.quaternion[0],
                                        world.time_ns)
                if self._log is not None and done % log_every == 0:
                    self._write_log(world)
            for r in self.sock.receive(t0 + (done + 1) * dt - time.monotonic()):
                self._handle_safely(r.message, r.sender)

    def _audience(self) -> list[tuple[str, int]]:
        """Where telemetry goes: the client port, and (not strict) the clients heard."""
        out = [self.client] if self.client is not None else []
        if not self.cfg.strict:
            now = time.monotonic()
            out += [a for a, heard in list(self.clients.items())  # camera thread too
                    if now - heard <= _CLIENT_TIMEOUT and a not in out]
        return out

    def _broadcast(self, messages: list) -> None:
        if self.muted or not messages:
            return
        for address in self._audience():
            for m in messages:
                self.sock.send(m, address)

    def _send_chunks(self, packets: list[bytes]) -> None:
        """One frame's chunks to the camera port of every host in the audience (from the
        camera's thread)."""
        for host in {address[0] for address in self._audience()}:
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

    def _reply_to(self, sender: tuple[str, int]) -> tuple[str, int]:
        """Strict: everything goes to the client port, as the competition simulator's does."""
        return self.client if self.cfg.strict and self.client is not None else sender

    def _send(self, messages: list, address: tuple[str, int]) -> None:
        if self.muted:
            return
        for m in messages:
            self.sock.send(m, address)

    def _heard(self, sender: tuple[str, int]) -> bool:
        """Remember a sender (at most ``_MAX_CLIENTS``, the stalest dropped); True if new."""
        now = time.monotonic()
        new = now - self.clients.get(sender, -math.inf) > _CLIENT_TIMEOUT
        self.clients[sender] = now
        if len(self.clients) > _MAX_CLIENTS:
            del self.clients[min(self.clients, key=self.clients.get)]
        return new

    def _handle_safely(self, message, sender: tuple[str, int]) -> None:
        """``_handle``, with a field no handler expected counted, never raised."""
        try:
            self._handle(message, sender)
        except (ValueError, TypeError, OverflowError, ArithmeticError, PacketError):
            self.rejected += 1

    def _handle(self, message, sender: tuple[str, int]) -> None:
        kind = message.get_type()
        new_client = self._heard(sender)
        world = self._world_of(sender)
        to = self._reply_to(sender)
        if kind == "HEARTBEAT" and (new_client or self.cfg.lockstep):
            # a new client hears us at once (lockstep has no clock of its own to stream on)
            armed = world is not None and world.armed
            self._send([heartbeat(mavlink.MAV_TYPE_QUADROTOR, armed)], to)
        elif kind == "COMMAND_LONG":
            self._command(message, sender, world)
        elif kind == "SET_ATTITUDE_TARGET" and world is not None:
            command = world.decode(message)
            if command is None:
                self.rejected += 1
                return
            self.commands += 1
            world.set_command(command, float(message.thrust))
            if self.cfg.lockstep:  # exactly one control period, then its telemetry
                out = world.advance_period()
                self._send(out + world.reply(message.time_boot_ms), to)
        elif kind == "ENCAPSULATED_DATA" and world is not None and not self.cfg.strict:
            data = bytes(message.data)
            if data[:1] == bytes([SET_STATE_TYPE]):
                target = state_from(SetState.unpack(data))
                if target is None:
                    self.rejected += 1
                    return
                packet = SetState.unpack(data)
                # a finished race's last status first: the reset may come before the stream
                # told the client (a client that saw the last gate itself)
                final = [world.race_status_message(0)] if world.finish_ns >= 0 else []
                world.teleport(target, packet.seed)
                self._send([*final, world.imu_message(), *world.reply(packet.request_id)], to)
        elif kind == "TIMESYNC" and message.tc1 == 0:
            now_ns = world.time_ns if world is not None else 0
            self._send([mavlink.MAVLink_timesync_message(now_ns, message.ts1)], to)

    def _command(self, message, sender, world: World | None) -> None:
        ack = mavlink.MAVLink_command_ack_message
        to = self._reply_to(sender)
        if message.command == SESSION_COMMAND and (self.cfg.lockstep or not self.cfg.strict):
            self._session(message, sender, to)  # strict real time: unknown, as the real one
        elif message.command == self.cfg.sim_reset_command and world is not None:
            if self.cfg.reset_delay > 0 and not self.cfg.lockstep and not self.cfg.strict:
                time.sleep(self.cfg.reset_delay)  # the simulator is busy resetting
            world.sim_reset()
            self._send([ack(message.command, mavlink.MAV_RESULT_ACCEPTED)], to)
        elif message.command == ARM_COMMAND and world is not None:
            if not math.isfinite(message.param1):
                self._send([ack(ARM_COMMAND, mavlink.MAV_RESULT_DENIED)], to)
                return
            world.arm(message.param1 > 0.5)
            self._send([ack(ARM_COMMAND, mavlink.MAV_RESULT_ACCEPTED),
                        heartbeat(mavlink.MAV_TYPE_QUADROTOR, world.armed)], to)
        else:
            self._send([ack(message.command, mavlink.MAV_RESULT_UNSUPPORTED)], to)

    def _session(self, message, sender, to) -> None:
        """ICARUS's session request (``icarus.bridge.link``); NaN parameters are refused."""
        ack = mavlink.MAVLink_command_ack_message
        params = (message.param1, message.param2, message.param3)
        if not all(math.isfinite(v) for v in params) or not 0 <= message.param1 < 1e4:
            self._send([ack(SESSION_COMMAND, mavlink.MAV_RESULT_DENIED, 0, 0)], to)
            return
        control_hz = int(round(message.param1))
        if control_hz <= 0:  # the client ends its session
            old = self.sessions.pop(sender, None)
            if old is not None:
                self.ended = [*self.ended[-7:], old.summary()]
                old.env.close()
            return
        wants_lockstep = message.param2 > 0.5
        reason = 0
        if wants_lockstep and not self.cfg.lockstep:
            reason = DENIED_REAL_TIME
        elif self.cfg.lockstep and not wants_lockstep:
            reason = DENIED_LOCKSTEP
        elif self.cfg.lockstep and control_hz > self.cfg.physics_hz:
            reason = DENIED_RATE
        elif self.cfg.lockstep and sender not in self.sessions \
                and len(self.sessions) >= _MAX_SESSIONS:
            reason = DENIED_BUSY
        if reason:
            self._send([ack(SESSION_COMMAND, mavlink.MAV_RESULT_DENIED, 0, reason)], to)
            return
        if self.cfg.lockstep:
            old = self.sessions.pop(sender, None)
            if old is not None:
                old.env.close()
            seed = int(abs(message.param3)) % 2**31
            self.sessions[sender] = World(self.cfg, seed, control_hz)
        features = 0 if self.cfg.strict else FEATURE_TELEPORT
        self._send([ack(SESSION_COMMAND, mavlink.MAV_RESULT_ACCEPTED, features,
                        self.cfg.physics_hz)], to)
