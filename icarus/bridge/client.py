"""The client side of the MAVLink bridge: one connection to a simulator, its telemetry, the
clock it runs on and the figures of the link (latency, IMU jitter, deadline misses).

``PeerLink`` is what the ``mavlink`` backend flies through (``backends/mavlink.py``) and what
``icarus fly`` measures and falls back on (``icarus.bridge.runner``). Frames are converted
here, at the boundary: telemetry arrives NED/FRD and is stored in ICARUS frames (world z up,
body FLU, ``icarus.bridge.link``); commands leave as FRD rates and normalized thrust.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..errors import IcarusUserError
from ..state import GRAVITY, DroneState, euler_to_quat, quat_to_rotmat, world_to_body
from .codecs import RACE_STATUS_TYPE, PacketError, RaceStatus, SetState
from .link import (
    DENIED_RATE,
    DENIED_REAL_TIME,
    RATES_RAD_S_FLAG,
    SESSION_COMMAND,
    SIM_RESET_COMMAND,
    MavlinkSocket,
    attitude_target,
    flip,
    flip_euler,
    flip_quaternion,
    format_address,
    heartbeat,
    mavlink,
    parse_address,
)


class MavlinkOptions(BaseModel):
    """``[env] backend_options`` of the ``mavlink`` backend (``--backend-option KEY=VALUE``)."""

    model_config = ConfigDict(extra="forbid")

    address: str = Field("udp:127.0.0.1:14550",
                         description="The simulator's MAVLink address, udp:HOST:PORT.")
    listen: str | None = Field(
        None, description="Local udp:HOST:PORT to receive on (default: an ephemeral port; the "
        "simulator answers the address a client sends from). Set it if the simulator sends "
        "to a fixed port.")
    lockstep: bool | Literal["auto"] = Field(
        "auto", description="true: require the lockstep handshake (icarus sim-server "
        "--lockstep); false: the wall clock; auto: lockstep if the peer accepts it.")
    rate_flag: int = Field(
        RATES_RAD_S_FLAG, ge=0, le=255, description="Bits OR-ed into SET_ATTITUDE_TARGET's "
        "type_mask besides ATTITUDE_IGNORE: 16 is the teams' flag for rates in rad/s "
        "(second-hand); 0 for a standard MAVLink peer.")
    roll_sign: Literal[-1, 1] = Field(
        -1, description="Sign of the roll rate sent, relative to body FRD (teams: inverted).")
    system: int = Field(1, ge=0, le=255, description="The simulator's MAVLink system id.")
    component: int = Field(1, ge=0, le=255, description="The simulator's component id.")
    connect_timeout: float = Field(5.0, gt=0, description="s to wait for the first HEARTBEAT.")
    request_timeout: float = Field(2.0, gt=0,
                                   description="s to wait for the answer to a step or reset.")
    telemetry_timeout: float = Field(
        0.5, gt=0, description="Wall clock: telemetry silent this long is a lost link, s.")
    heartbeat_grace: float = Field(
        0.5, gt=0, description="Wall clock: a HEARTBEAT overdue by this long (past the "
        "peer's own interval) is a lost link, s.")
    reset: Literal["auto", "teleport", "sim_reset"] = Field(
        "auto", description="teleport: ICARUS's set-state packet (icarus sim-server); "
        "sim_reset: the simulator's own reset command, then wait for a new race start; auto: "
        "teleport if the peer accepted an ICARUS session.")
    sim_reset_command: int = Field(
        SIM_RESET_COMMAND, ge=0, le=65535,
        description="COMMAND_LONG id of the simulator's reset (see VADR-TS-003).")
    settle_timeout: float = Field(8.0, gt=0, description="s to wait for a sim_reset to settle.")

    @field_validator("address", "listen")
    @classmethod
    def _address(cls, value: str | None) -> str | None:
        if value is not None:
            parse_address(value)  # one line naming the value if it is not udp:HOST:PORT
        return value


class LinkLost(IcarusUserError):
    """The peer stopped sending (telemetry or heartbeat) on the wall clock."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


@dataclass
class Pose:
    """The newest pose the peer sent, in ICARUS frames."""

    position: np.ndarray  # (3,) world, m
    quaternion: np.ndarray  # (4,) w, x, y, z body FLU -> world
    velocity: np.ndarray  # (3,) world, m/s
    rates: np.ndarray  # (3,) body FLU, rad/s
    peer_time: float  # s, the peer's clock
    arrival: float  # s, local monotonic clock


@dataclass
class LinkStats:
    """What the link measured (local clock, s, unless noted)."""

    deadline_misses: int = 0
    steps: int = 0
    latency: list[float] = field(default_factory=list)  # telemetry used -> command at the peer
    compute: list[float] = field(default_factory=list)  # observation delivered -> command sent
    round_trip: list[float] = field(default_factory=list)  # TIMESYNC
    imu_intervals: list[float] = field(default_factory=list)  # by time_usec
    imu_arrival_intervals: list[float] = field(default_factory=list)
    collisions: int = 0  # COLLISION samples
    contact_episodes: int = 0  # runs of samples (a new one after 0.1 s without)
    heartbeats: int = 0
    bad_packets: int = 0


class PeerLink:
    """One MAVLink connection to a simulator flying one drone (see the module docstring)."""

    def __init__(self, options: MavlinkOptions, drone, control_hz: int, seed: int = 0):
        self.options = options
        self.drone = drone
        self.control_hz = control_hz
        self.dt = 1.0 / control_hz
        self.peer = parse_address(options.address)
        self.name = format_address(self.peer)
        listen = parse_address(options.listen, "listen") if options.listen else (
            "127.0.0.1" if self.peer[0] in ("127.0.0.1", "localhost") else "0.0.0.0", 0)
        self.sock = MavlinkSocket(listen)
        self.stats = LinkStats()
        self.pose: Pose | None = None
        self.race: RaceStatus | None = None
        self._answered: deque = deque(maxlen=64)  # request ids the peer has answered
        self.finished_race: RaceStatus | None = None
        self.actuators: np.ndarray | None = None
        self.imu_pending: list = []  # (time_usec, accel FLU, gyro FLU) since the last period
        self.imu_last: tuple | None = None
        self._imu_weighted_from: float | None = None
        self._period_force: np.ndarray | None = None
        self._last_imu_usec: int | None = None
        self._last_imu_arrival: float | None = None
        self.last_telemetry: float | None = None
        self.last_heartbeat: float | None = None
        self._heartbeat_intervals: deque = deque(maxlen=5)
        self._offsets: deque = deque()  # (arrival, peer_time - arrival)
        self._last_contact: float | None = None
        self._acks: dict[int, object] = {}
        self.sent: deque = deque(maxlen=256)  # (local time, CTBR command) of each command
        self._sent_heartbeat = 0.0
        self._sequence = 0
        self.lockstep = False
        self.session = False
        self.closed = False
        self._tick: float | None = None  # peer time of the current control tick
        self._delivered: float | None = None  # local time the last observation was delivered
        self.seed = seed
        self.connect()

    # --- plumbing ---------------------------------------------------------------------

    def send(self, message) -> None:
        self.sock.send(message, self.peer)

    def _keepalive(self, now: float) -> None:
        if now - self._sent_heartbeat >= 0.5:  # >= 2 Hz, as the simulator asks
            self.send(heartbeat())
            self._sent_heartbeat = now

    def poll(self, timeout: float = 0.0) -> int:
        """Read what arrived within ``timeout`` s; returns the number of messages."""
        received = self.sock.receive(timeout)
        for r in received:  # this socket talks to the one peer: whatever port it sends from
            self._dispatch(r.message, r.arrival)
        self._keepalive(time.monotonic())
        self.stats.bad_packets = self.sock.bad
        return len(received)

    def _peer_clock(self, peer_time: float, arrival: float) -> None:
        self._offsets.append((arrival, peer_time - arrival))
        while self._offsets and arrival - self._offsets[0][0] > 2.0:
            self._offsets.popleft()

    def peer_now(self, now: float | None = None) -> float | None:
        """The peer's clock now (s), from its least-delayed timestamp of the last 2 s."""
        if not self._offsets:
            return None
        now = time.monotonic() if now is None else now
        return now + max(o for _, o in self._offsets)

    def _dispatch(self, m, arrival: float) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if self.last_heartbeat is not None and arrival - self.last_heartbeat > 0.05:
                self._heartbeat_intervals.append(arrival - self.last_heartbeat)  # not a reply
            self.last_heartbeat = arrival
            self.stats.heartbeats += 1
            return
        if kind == "COMMAND_ACK":
            self._acks[m.command] = m
            return
        if kind == "TIMESYNC":
            if m.tc1 == 0:  # the peer asks: answer with our clock
                self.send(mavlink.MAVLink_timesync_message(time.monotonic_ns(), m.ts1))
            elif m.ts1 > 0:  # the answer to ours
                rtt = (time.monotonic_ns() - m.ts1) / 1e9
                if 0 <= rtt < 5:
                    self.stats.round_trip.append(rtt)
            return
        self.last_telemetry = arrival
        if kind == "HIGHRES_IMU":
            accel = np.array([m.xacc, m.yacc, m.zacc])
            gyro = np.array([m.xgyro, m.ygyro, m.zgyro])
            if self._last_imu_usec is not None and m.time_usec > self._last_imu_usec:
                self.stats.imu_intervals.append((m.time_usec - self._last_imu_usec) / 1e6)
                self.stats.imu_arrival_intervals.append(arrival - self._last_imu_arrival)
            if self._last_imu_usec is None or m.time_usec > self._last_imu_usec:
                self.imu_last = (m.time_usec, flip(accel), flip(gyro))
                self.imu_pending.append(self.imu_last)
                self._last_imu_usec, self._last_imu_arrival = m.time_usec, arrival
            self._peer_clock(m.time_usec / 1e6, arrival)
        elif kind == "ODOMETRY":
            q = flip_quaternion(np.array(m.q))
            velocity_body = flip(np.array([m.vx, m.vy, m.vz]))
            rotmat = quat_to_rotmat(q[None])[0]
            self.pose = Pose(flip(np.array([m.x, m.y, m.z])), q, rotmat @ velocity_body,
                             flip(np.array([m.rollspeed, m.pitchspeed, m.yawspeed])),
                             m.time_usec / 1e6, arrival)
            self._peer_clock(m.time_usec / 1e6, arrival)
            self._have_odometry = True
        elif kind == "LOCAL_POSITION_NED" and not getattr(self, "_have_odometry", False):
            self._local = (flip(np.array([m.x, m.y, m.z])), flip(np.array([m.vx, m.vy, m.vz])))
            self._pose_from_parts(m.time_boot_ms / 1e3, arrival)
        elif kind == "ATTITUDE" and not getattr(self, "_have_odometry", False):
            rpy = flip_euler(np.array([m.roll, m.pitch, m.yaw]))
            self._attitude = (euler_to_quat(rpy[None])[0],
                              flip(np.array([m.rollspeed, m.pitchspeed, m.yawspeed])))
            self._pose_from_parts(m.time_boot_ms / 1e3, arrival)
        elif kind == "ENCAPSULATED_DATA":
            data = bytes(m.data)
            if data[:1] == bytes([RACE_STATUS_TYPE]):
                try:
                    status = RaceStatus.unpack(data)
                except PacketError:
                    self.stats.bad_packets += 1
                    return
                self.race = status
                if m.seqnr:  # the answer to request m.seqnr (0: the periodic stream)
                    self._answered.append(m.seqnr)
                if status.finished:
                    self.finished_race = status
                self._peer_clock(status.sim_boot_time_ms / 1e3, arrival)
        elif kind == "COLLISION":
            self.stats.collisions += 1
            if self._last_contact is None or arrival - self._last_contact > 0.1:
                self.stats.contact_episodes += 1
            self._last_contact = arrival
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            self.actuators = np.array(m.actuator[:4])

    def _pose_from_parts(self, peer_time: float, arrival: float) -> None:
        """ATTITUDE + LOCAL_POSITION_NED, for a peer that streams no ODOMETRY."""
        local, attitude = getattr(self, "_local", None), getattr(self, "_attitude", None)
        if local is not None and attitude is not None:
            self.pose = Pose(local[0], attitude[0], local[1], attitude[1], peer_time, arrival)
        self._peer_clock(peer_time, arrival)

    def _wait(self, done, timeout: float, what: str, hint: str = "") -> None:
        """Poll until ``done()``; after ``timeout`` s one line naming the peer and ``what``."""
        end = time.monotonic() + timeout
        while not done():
            left = end - time.monotonic()
            if left <= 0:
                raise IcarusUserError(f"the simulator at {self.name} did not answer {what} "
                                      f"within {timeout:g} s{hint}")
            self.poll(min(left, 0.05))

    # --- connection -------------------------------------------------------------------

    def connect(self) -> None:
        """Wait for the peer's HEARTBEAT, then ask for an ICARUS session (lockstep or not)."""
        o = self.options
        self.send(heartbeat())
        self._sent_heartbeat = time.monotonic()
        try:
            self._wait(lambda: self.last_heartbeat is not None, o.connect_timeout,
                       "with a HEARTBEAT", "; is it running at that address? (`icarus "
                       f"sim-server --port {self.peer[1]}` starts one on loopback)")
        except IcarusUserError:
            self.close()
            raise
        wants = [True, False] if o.lockstep == "auto" else [bool(o.lockstep)]
        for lockstep in wants:
            ack = self._session(lockstep)
            if ack is None:  # not an ICARUS sim-server: the competition simulator
                if o.lockstep is True:
                    self.close()
                    raise IcarusUserError(
                        f"the simulator at {self.name} did not answer the lockstep request "
                        "(it is not `icarus sim-server --lockstep`); set backend option "
                        "lockstep=false to fly it on the wall clock")
                break
            if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                self.session, self.lockstep = True, lockstep
                break
            reason = ack.result_param2
            if reason == DENIED_RATE:
                self.close()
                raise IcarusUserError(
                    f"the simulator at {self.name} has a physics rate that control_hz "
                    f"{self.control_hz} does not divide; use a control rate that divides "
                    "its --physics-hz (50 does 500)")
            if o.lockstep is not True and reason == DENIED_REAL_TIME:
                continue
            self.close()
            if reason == DENIED_REAL_TIME:
                raise IcarusUserError(f"the simulator at {self.name} runs in real time; set "
                                      "backend option lockstep=false (or auto), or start "
                                      "`icarus sim-server --lockstep`")
            raise IcarusUserError(f"the simulator at {self.name} runs in lockstep; set "
                                  "backend option lockstep=true (or auto)")
        if not self.lockstep and self.control_hz >= 100:
            self.close()
            raise IcarusUserError(f"control_hz {self.control_hz}: the competition simulator "
                                  "takes commands under 100 Hz on the wall clock; use 50")
        if o.reset == "teleport" and not self.session:
            self.close()
            raise IcarusUserError(f"the simulator at {self.name} does not take ICARUS's "
                                  "set-state packet; use backend option reset=sim_reset")
        self.teleport = o.reset == "teleport" or (o.reset == "auto" and self.session)

    def _session(self, lockstep: bool):
        self._acks.pop(SESSION_COMMAND, None)
        self.send(mavlink.MAVLink_command_long_message(
            self.options.system, self.options.component, SESSION_COMMAND, 0,
            float(self.control_hz), 1.0 if lockstep else 0.0, float(self.seed % 2**24),
            0.0, 0.0, 0.0, 0.0))
        try:
            self._wait(lambda: SESSION_COMMAND in self._acks,
                       min(1.0, self.options.request_timeout), "the session request")
        except IcarusUserError:
            return None
        return self._acks.pop(SESSION_COMMAND)

    def close(self) -> None:
        """End the session and release the socket (safe to call twice)."""
        if self.closed:
            return
        self.closed = True
        if self.session:
            self.send(mavlink.MAVLink_command_long_message(
                self.options.system, self.options.component, SESSION_COMMAND, 0,
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        self.sock.close()

    # --- requests ---------------------------------------------------------------------

    def _next_sequence(self) -> int:
        self._sequence = (self._sequence + 1) % 65536 or 1
        return self._sequence

    def reset(self, state: DroneState, seed: int) -> None:
        """Put the drone in ``state`` (row 0, ICARUS frames): teleport, or the simulator's
        own reset and a wait for the new race start (the drone is then where it puts it)."""
        request = self._next_sequence()
        self.imu_pending, self._imu_weighted_from = [], None
        if self.teleport:
            packet = SetState(request, seed % 2**32, tuple(flip(state.position[0])),
                              tuple(flip_quaternion(state.quaternion[0])),
                              tuple(flip(state.velocity[0])),
                              tuple(flip(state.angular_velocity[0]))).pack()
            self._answered: deque = deque(maxlen=64)  # request ids the peer has answered
            self.send(mavlink.MAVLink_encapsulated_data_message(
                request, list(packet) + [0] * (253 - len(packet))))
            self._wait(lambda: request in self._answered and self.pose is not None,
                       self.options.request_timeout, f"the reset (set-state request {request})")
        else:
            before = None if self.race is None else self.race.race_start_boot_time_ms
            self.send(mavlink.MAVLink_command_long_message(
                self.options.system, self.options.component, self.options.sim_reset_command,
                0, 0, 0, 0, 0, 0, 0, 0))
            self._wait(lambda: self.race is not None
                       and self.race.race_start_boot_time_ms != before,
                       self.options.settle_timeout,
                       f"the reset (command {self.options.sim_reset_command}) with a new race "
                       "start")
        self._tick = None
        self._delivered = time.monotonic()
        self.last_telemetry = self._delivered
        self._period_force = self._take_imu()

    def command(self, command: np.ndarray, sequence: int = 0) -> None:
        """Send one CTBR command (ICARUS units) as SET_ATTITUDE_TARGET."""
        self.sent.append((time.monotonic(), np.array(command[:4], dtype=np.float64)))
        thrust = float(np.clip(command[0] / self.drone.max_collective_accel, 0.0, 1.0))
        rates = flip(command[1:4])
        rates[0] *= self.options.roll_sign
        self.send(attitude_target(sequence, thrust, rates, self.options.rate_flag,
                                  (self.options.system, self.options.component)))

    def step(self, command: np.ndarray) -> None:
        """One control period under ``command``: lockstep (the answer marks its end) or
        the wall clock (paced by the peer's timestamps, misses counted)."""
        if self.pose is None:
            raise IcarusUserError(
                f"the simulator at {self.name} streams no pose (ODOMETRY, or "
                "LOCAL_POSITION_NED and ATTITUDE); the mavlink backend needs it (round-1 "
                "builds, `icarus sim-server` without --no-pose); docs/competition.md")
        self.stats.steps += 1
        if self.lockstep:
            sequence = self._next_sequence()
            self.command(command, sequence)
            self._wait(lambda: sequence in self._answered, self.options.request_timeout,
                       f"step {sequence} (SET_ATTITUDE_TARGET, lockstep)")
        else:
            self._step_wall_clock(command)
        self._period_force = self._take_imu()

    def check_alive(self, now: float) -> None:
        """Raise ``LinkLost`` when telemetry or the heartbeat has stopped."""
        o = self.options
        if self.last_telemetry is not None and now - self.last_telemetry > o.telemetry_timeout:
            raise LinkLost(f"telemetry lost: nothing from {self.name} for "
                           f"{now - self.last_telemetry:.2f} s")
        if self.last_heartbeat is not None:
            interval = (float(np.median(self._heartbeat_intervals))
                        if self._heartbeat_intervals else 1.0)
            if now - self.last_heartbeat > interval + o.heartbeat_grace:
                raise LinkLost(f"heartbeat lost: none from {self.name} for "
                               f"{now - self.last_heartbeat:.2f} s (it sends one every "
                               f"{interval:.2f} s)")

    def _step_wall_clock(self, command: np.ndarray) -> None:
        self.poll(0.0)
        now = time.monotonic()
        self.check_alive(now)
        sequence = self._next_sequence()
        self.command(command, sequence)
        self.send(mavlink.MAVLink_timesync_message(0, time.monotonic_ns()))
        sent = time.monotonic()
        if self._delivered is not None and self.pose is not None:
            compute = sent - self._delivered
            rtt = self.stats.round_trip[-1] if self.stats.round_trip else 0.0
            self.stats.compute.append(compute)
            # the telemetry's age when the pilot used it, the pilot's time, the command's trip
            self.stats.latency.append((sent - self.pose.arrival) + rtt)
        peer = self.peer_now(sent)
        if self._tick is None:
            self._tick = peer
        deadline = self._tick + self.dt
        if peer > deadline:  # the period this command was for is over: a miss
            self.stats.deadline_misses += 1
            deadline = peer + self.dt
        while True:
            now = time.monotonic()
            left = deadline - self.peer_now(now)
            if left <= 0:
                break
            self.poll(min(left, 0.005))
            self.check_alive(time.monotonic())
        self._tick = deadline
        self._delivered = time.monotonic()

    # --- the state --------------------------------------------------------------------

    def _take_imu(self) -> np.ndarray | None:
        """The accelerometer over the period just ended: the IMU samples since the last
        one, each weighted by its ``time_usec`` interval from the sample before; the newest
        sample if none arrived; None before any."""
        samples, self.imu_pending = self.imu_pending, []
        if not samples:
            return None if self.imu_last is None else self.imu_last[1].copy()
        before = self._imu_weighted_from
        times = np.array([s[0] for s in samples], dtype=np.float64)
        previous = np.concatenate([[before if before is not None else times[0] - 1], times[:-1]])
        weights = np.maximum(times - previous, 1.0)
        self._imu_weighted_from = times[-1]
        accel = np.array([s[1] for s in samples])
        return (weights[:, None] * accel).sum(axis=0) / weights.sum()

    def state(self) -> DroneState:
        """The newest pose as a one-drone ``DroneState`` (fresh arrays)."""
        p = self.pose
        force = self._period_force
        if force is None:  # before any IMU sample: as if held still
            force = world_to_body(quat_to_rotmat(p.quaternion[None]),
                                  np.array([[0.0, 0.0, GRAVITY]]))[0]
        q = p.quaternion / np.linalg.norm(p.quaternion)
        return DroneState(p.position[None].copy(), q[None].copy(), p.velocity[None].copy(),
                          p.rates[None].copy(), force[None].copy())


def percentile_ms(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (s) in ms, None when empty."""
    return None if not values else float(np.percentile(np.asarray(values) * 1e3, q))


def link_figures(stats: LinkStats) -> dict:
    """The link's figures for a report (ms; None where nothing was measured)."""
    intervals = stats.imu_intervals

    def spread(values):
        return {"p50": percentile_ms(values, 50), "p99": percentile_ms(values, 99),
                "max": percentile_ms(values, 100)}

    return {
        "deadline_misses": stats.deadline_misses,
        "steps": stats.steps,
        "latency_ms": spread(stats.latency),
        "compute_ms": spread(stats.compute),
        "round_trip_ms": spread(stats.round_trip),
        "imu": {
            "rate_hz": (None if not intervals else float(1.0 / np.mean(intervals))),
            "interval_ms": spread(intervals),
            "interval_std_ms": (None if not intervals else float(np.std(intervals) * 1e3)),
            "arrival_jitter_ms": (None if len(stats.imu_arrival_intervals) < 2 else float(
                np.std(np.subtract(stats.imu_arrival_intervals, intervals[-len(
                    stats.imu_arrival_intervals):])) * 1e3)),
        },
        "collision_samples": stats.collisions,
        "contact_episodes": stats.contact_episodes,
        "heartbeats": stats.heartbeats,
        "bad_packets": stats.bad_packets,
    }
