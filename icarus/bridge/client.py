"""The client side of the MAVLink bridge: one connection to a simulator, its telemetry, the
clock it runs on and the figures of the link (latency, IMU jitter, deadline misses).

``PeerLink`` is what the ``mavlink`` backend flies through (``backends/mavlink.py``) and what
``icarus fly`` measures and falls back on (``icarus.bridge.runner``). Frames are converted
here, at the boundary: telemetry arrives NED/FRD and is stored in ICARUS frames (world z up,
body FLU, ``icarus.bridge.link``); commands leave as FRD rates and normalized thrust.

Why this module is long: ``PeerLink`` is one session with a simulator, a state machine
whose states (waiting for the HEARTBEAT, the session probe, arming, SIM_RESET and the
race start, stepping in lockstep or on the wall clock, the failsafe) read and write the
same telemetry and clock; cut apart, each piece would need all of it. Its options
(``options.py``) and figures (``figures.py``) live apart.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import IcarusUserError
from ..state import GRAVITY, DroneState, euler_to_quat, quat_to_rotmat, world_to_body
from .codecs import RACE_STATUS_TYPE, PacketError, RaceStatus, SetState
from .figures import LinkStats, link_figures, percentile_ms  # noqa: F401  (re-exported)
from .link import (
    ARM_COMMAND,
    ARMED_FLAG,
    CLIENT_PORT,
    DENIED_BUSY,
    DENIED_LOCKSTEP,
    DENIED_RATE,
    DENIED_REAL_TIME,
    FEATURE_TELEPORT,
    SESSION_COMMAND,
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
from .options import MavlinkOptions
from .throttle import ThrottleCurve

#: ODOMETRY child_frame_id values whose velocity is in the body frame (else: the world's).
_BODY_FRAMES = {mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_BODY_NED,
                mavlink.MAV_FRAME_BODY_OFFSET_NED}
_WATCHED_ACKS = (SESSION_COMMAND, ARM_COMMAND)


def race_settled(before: int | None, status: RaceStatus | None) -> bool:
    """A reset has settled when the race start is >= 0, new (not the one seen before the
    reset) and not ahead of the simulator's clock (the start may be announced early)."""
    return (status is not None and status.started
            and status.race_start_boot_time_ms != before)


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


class PeerLink:
    """One MAVLink connection to a simulator flying one drone (see the module docstring)."""

    def __init__(self, options: MavlinkOptions, drone, control_hz: int, seed: int = 0):
        self.options = options
        self.drone = drone
        self.control_hz = control_hz
        self.dt = 1.0 / control_hz
        self.peer = parse_address(options.address)
        self.listen = parse_address(options.listen, "listen")
        self.name = format_address(self.peer)
        self.sock = MavlinkSocket(self.listen)
        self.curve = ThrottleCurve.build(drone.max_collective_accel, options.hover_throttle,
                                         options.throttle_table)
        self._rate_gain = (np.array([options.roll_sign, options.pitch_sign, options.yaw_sign],
                                    dtype=np.float64) / np.asarray(options.rate_scale))
        self.stats = LinkStats()
        self.pose: Pose | None = None
        self.race: RaceStatus | None = None
        self._answered: deque = deque(maxlen=64)  # request ids the peer has answered
        self.finished_race: RaceStatus | None = None
        self.actuators: np.ndarray | None = None
        self.imu_pending: list = []  # (time_usec, accel FLU, gyro FLU) since the last period
        self.imu_log: list | None = None  # every IMU sample, when a caller sets a list here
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
        self._sent_arm = -math.inf
        self.armed = False
        self._sequence = 0
        self._resets = 0
        self.lockstep = False
        self.session = False
        self.teleport = False
        self.closed = False
        self._have_odometry = False
        self._local = self._attitude = None
        self._tick: float | None = None  # peer time of the current control tick
        self._delivered: float | None = None  # local time the last observation was delivered
        #: Fly without a pose (the deployable observation: camera and IMU); ``state()`` then
        #: holds the reset pose and carries the IMU.
        self.pose_free = False
        self._held: DroneState | None = None
        self.seed = seed
        self.connect()

    # --- plumbing ---------------------------------------------------------------------

    def send(self, message) -> None:
        self.sock.send(message, self.peer)

    def _command_long(self, command: int, *params: float) -> None:
        values = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(
            self.options.system, self.options.component, command, 0, *values))

    def _keepalive(self, now: float) -> None:
        if now - self._sent_heartbeat >= 0.5:  # >= 2 Hz, as the simulator asks
            self.send(heartbeat())
            self._sent_heartbeat = now
        if self.options.arm and not self.armed and self.last_heartbeat is not None:
            # re-arm every 0.4 s until it latches, as the example (lockstep: simulated s)
            clock = (self.race.sim_boot_time_ms / 1e3 if self.lockstep and self.race
                     else now)
            if abs(clock - self._sent_arm) >= 0.4:
                self._command_long(ARM_COMMAND, 1.0)
                self._sent_arm = clock

    def poll(self, timeout: float = 0.0) -> int:
        """Read what arrived within ``timeout`` s; returns the number of messages."""
        received = self.sock.receive(timeout)
        for r in received:  # this socket talks to the one peer: whatever port it sends from
            self._dispatch(r.message, r.arrival, r.sender)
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

    def _finite(self, *values) -> bool:
        if all(np.isfinite(np.asarray(v, dtype=np.float64)).all() for v in values):
            return True
        self.stats.nonfinite += 1  # dropped: the link goes silent, never NaN to the pilot
        return False

    def _dispatch(self, m, arrival: float, sender: tuple[str, int] | None = None) -> None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.type == mavlink.MAV_TYPE_GCS:
                return  # another ground station (or ourselves): not the simulator
            if self.last_heartbeat is None and sender is not None:
                self.peer, self.name = sender, format_address(sender)  # answer whoever sent it
            if self.last_heartbeat is not None and arrival - self.last_heartbeat > 0.25:
                # not a reply to ours (those come within a few ms of the stream's own)
                self._heartbeat_intervals.append(arrival - self.last_heartbeat)
            self.last_heartbeat = arrival
            self.armed = bool(m.base_mode & ARMED_FLAG)
            self.stats.heartbeats += 1
            return
        if kind == "COMMAND_ACK":
            if m.command in (*_WATCHED_ACKS, self.options.sim_reset_command):
                self._acks[m.command] = m
            if m.command == ARM_COMMAND and m.result == mavlink.MAV_RESULT_ACCEPTED:
                self.armed = True
            return
        if kind == "TIMESYNC":
            if m.tc1 == 0:  # the peer asks: answer with our clock
                self.send(mavlink.MAVLink_timesync_message(time.monotonic_ns(), m.ts1))
            elif m.ts1 > 0:  # the answer to ours
                rtt = (time.monotonic_ns() - m.ts1) / 1e9
                if 0 <= rtt < 5:
                    self.stats.round_trip.append(rtt)
            return
        if kind == "HIGHRES_IMU":
            accel = np.array([m.xacc, m.yacc, m.zacc])
            gyro = np.array([m.xgyro, m.ygyro, m.zgyro])
            if not self._finite(accel, gyro):
                return
            self.last_telemetry = arrival
            if self._last_imu_usec is not None and m.time_usec > self._last_imu_usec:
                self.stats.imu_intervals.append((m.time_usec - self._last_imu_usec) / 1e6)
                self.stats.imu_arrival_intervals.append(arrival - self._last_imu_arrival)
            if self._last_imu_usec is None or m.time_usec > self._last_imu_usec:
                self.imu_last = (m.time_usec, flip(accel), flip(gyro))
                self.imu_pending.append(self.imu_last)
                if self.imu_log is not None:
                    self.imu_log.append(self.imu_last)
                self._last_imu_usec, self._last_imu_arrival = m.time_usec, arrival
            self._peer_clock(m.time_usec / 1e6, arrival)
        elif kind == "ODOMETRY":
            parts = (m.q, [m.x, m.y, m.z], [m.vx, m.vy, m.vz],
                     [m.rollspeed, m.pitchspeed, m.yawspeed])
            if not self._finite(*parts) or not np.linalg.norm(m.q) > 0:
                return
            self.last_telemetry = arrival
            q = flip_quaternion(np.array(m.q))
            q = q / np.linalg.norm(q)
            velocity = flip(np.array(parts[2]))
            if m.child_frame_id in _BODY_FRAMES:  # else the velocity is in the world frame
                velocity = quat_to_rotmat(q[None])[0] @ velocity
            self.pose = Pose(flip(np.array(parts[1])), q, velocity, flip(np.array(parts[3])),
                             m.time_usec / 1e6, arrival)
            self._peer_clock(m.time_usec / 1e6, arrival)
            self._have_odometry = True
        elif kind == "LOCAL_POSITION_NED" and not self._have_odometry:
            if not self._finite([m.x, m.y, m.z, m.vx, m.vy, m.vz]):
                return
            self.last_telemetry = arrival
            self._local = (flip(np.array([m.x, m.y, m.z])), flip(np.array([m.vx, m.vy, m.vz])))
            self._pose_from_parts(m.time_boot_ms / 1e3, arrival)
        elif kind == "ATTITUDE" and not self._have_odometry:
            if not self._finite([m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed]):
                return
            self.last_telemetry = arrival
            rpy = flip_euler(np.array([m.roll, m.pitch, m.yaw]))
            self._attitude = (euler_to_quat(rpy[None])[0],
                              flip(np.array([m.rollspeed, m.pitchspeed, m.yawspeed])))
            self._pose_from_parts(m.time_boot_ms / 1e3, arrival)
        elif kind == "ENCAPSULATED_DATA":
            data = bytes(m.data)
            if data[:1] == bytes([RACE_STATUS_TYPE]):  # type 2 (track info): not read
                try:
                    status = RaceStatus.unpack(data)
                except PacketError:
                    self.stats.bad_packets += 1
                    return
                self.race = status
                if m.seqnr:  # the answer to request m.seqnr (0: the periodic stream)
                    self._answered.append(m.seqnr)
                if status.finished and self.finished_race is None:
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
        if self._local is not None and self._attitude is not None:
            self.pose = Pose(self._local[0], self._attitude[0], self._local[1],
                             self._attitude[1], peer_time, arrival)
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
        """Wait for the simulator's HEARTBEAT (or send first), then ask for an ICARUS
        session: an ICARUS sim-server answers it, any other peer is flown on the wall clock."""
        try:
            self._await_heartbeat()
            self._open_session()
        except IcarusUserError:
            self.close()
            raise

    def _await_heartbeat(self) -> None:
        o = self.options
        listen = format_address(self.sock.address)
        if o.send_first:
            self.send(heartbeat())
            self._sent_heartbeat = time.monotonic()
            hint = ("; is it running at that address? (`icarus sim-server --port "
                    f"{self.peer[1]}` starts one on loopback)")
            self._wait(lambda: self.last_heartbeat is not None, o.connect_timeout,
                       "with a HEARTBEAT", hint)
            return
        end = time.monotonic() + o.connect_timeout
        while self.last_heartbeat is None:
            left = end - time.monotonic()
            if left <= 0:
                raise IcarusUserError(
                    f"no HEARTBEAT from the simulator on {listen} within "
                    f"{o.connect_timeout:g} s: is it running and streaming to this port "
                    f"(its client port, {CLIENT_PORT} by default)? Set backend option "
                    "listen=udp:HOST:PORT to its client port, or send_first=true for a "
                    "peer that waits to be spoken to")
            received = self.sock.receive(min(left, 0.05))
            for r in received:
                self._dispatch(r.message, r.arrival, r.sender)

    def _open_session(self) -> None:
        o = self.options
        wants = [True, False] if o.lockstep == "auto" else [bool(o.lockstep)]
        reasons = (DENIED_REAL_TIME, DENIED_LOCKSTEP, DENIED_RATE, DENIED_BUSY)
        for lockstep in wants:
            ack = self._session(lockstep)
            icarus = ack is not None and (
                ack.result == mavlink.MAV_RESULT_ACCEPTED
                or (ack.result == mavlink.MAV_RESULT_DENIED and ack.result_param2 in reasons))
            if not icarus:  # no answer, or a standard one: not an ICARUS server
                if o.lockstep is True:
                    answer = ("no answer" if ack is None else
                              f"result {ack.result}, the standard answer to an unknown command")
                    raise IcarusUserError(
                        f"the simulator at {self.name} is not an ICARUS sim-server ({answer} "
                        "to the session request), so it has no lockstep; set backend option "
                        "lockstep=false to fly it on the wall clock")
                break
            if ack.result == mavlink.MAV_RESULT_ACCEPTED:
                self.session, self.lockstep = True, lockstep
                self.teleport = bool(ack.progress & FEATURE_TELEPORT)
                break
            reason = ack.result_param2
            if reason == DENIED_RATE:
                raise IcarusUserError(
                    f"the simulator at {self.name} has a physics rate that control_hz "
                    f"{self.control_hz} cannot be scheduled on; use a control rate at most "
                    "its --physics-hz (50 is the competition's)")
            if reason == DENIED_BUSY:
                raise IcarusUserError(f"the simulator at {self.name} holds as many lockstep "
                                      "sessions as it takes; close another client or start "
                                      "another sim-server")
            if o.lockstep is not True and reason == DENIED_REAL_TIME:
                continue
            if reason == DENIED_REAL_TIME:
                raise IcarusUserError(f"the simulator at {self.name} runs in real time; set "
                                      "backend option lockstep=false (or auto), or start "
                                      "`icarus sim-server --lockstep`")
            raise IcarusUserError(
                f"the simulator at {self.name} runs in lockstep (icarus sim-server "
                "--lockstep), so a wall-clock client would wait forever; set backend option "
                "lockstep=true (or auto), or, for `icarus fly`, start sim-server without "
                "--lockstep")
        if not self.lockstep and self.control_hz >= 100:
            raise IcarusUserError(f"control_hz {self.control_hz}: the competition simulator "
                                  "takes commands under 100 Hz on the wall clock; use 50")
        if o.reset == "teleport" and not self.teleport:
            raise IcarusUserError(f"the simulator at {self.name} does not take ICARUS's "
                                  "set-state packet; use backend option reset=sim_reset")
        if o.reset == "sim_reset":
            self.teleport = False

    def _session(self, lockstep: bool):
        self._acks.pop(SESSION_COMMAND, None)
        self._command_long(SESSION_COMMAND, self.control_hz, 1.0 if lockstep else 0.0,
                           self.seed % 2**24)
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
            self._command_long(SESSION_COMMAND, 0.0)
        self.sock.close()

    # --- requests ---------------------------------------------------------------------

    def _next_sequence(self) -> int:
        self._sequence = (self._sequence + 1) % 65536 or 1
        return self._sequence

    def reset(self, state: DroneState, seed: int) -> None:
        """Put the drone in ``state`` (row 0, ICARUS frames): teleport, or the simulator's
        own reset and a wait for its new race to start (the drone is then where it puts it).
        With ``race_once``, every reset after the first leaves the simulator alone."""
        self._resets += 1
        self._held = state.subset(np.array([0])).copy()
        if self.options.race_once and self._resets > 1:
            return
        request = self._next_sequence()
        self.imu_pending, self._imu_weighted_from = [], None
        if self.teleport:
            packet = SetState(request, seed % 2**32, tuple(flip(state.position[0])),
                              tuple(flip_quaternion(state.quaternion[0])),
                              tuple(flip(state.velocity[0])),
                              tuple(flip(state.angular_velocity[0]))).pack()
            self._answered = deque(maxlen=64)
            self.send(mavlink.MAVLink_encapsulated_data_message(
                request, list(packet) + [0] * (253 - len(packet))))
            self._wait(lambda: request in self._answered
                       and (self.pose is not None or self.pose_free),
                       self.options.request_timeout, f"the reset (set-state request {request})")
        else:
            self._sim_reset()
        self._tick = None
        self._delivered = time.monotonic()
        self.last_telemetry = self._delivered
        self._period_force = self._take_imu()

    def _sim_reset(self) -> None:
        """SIM_RESET, then throttle-down commands each period until the new race starts
        (``race_settled``); the simulator's clock is stepped through the wait in lockstep."""
        o = self.options
        if self.race is None:  # learn the race start before the reset, if it sends one
            try:
                self._wait(lambda: self.race is not None, min(1.0, o.request_timeout),
                           "with a race status")
            except IcarusUserError:
                pass
        before = None if self.race is None else self.race.race_start_boot_time_ms
        code = o.sim_reset_command
        self._acks.pop(code, None)
        self.finished_race = None
        self.armed = False  # a reset may disarm: re-arm until the HEARTBEAT says armed
        self._command_long(code)
        self._sent_arm = -math.inf
        end = time.monotonic() + o.settle_timeout
        idle = np.zeros(4)
        while not (race_settled(before, self.race) and (self.armed or not o.arm)):
            ack = self._acks.get(code)
            if ack is not None and ack.result != mavlink.MAV_RESULT_ACCEPTED:
                raise IcarusUserError(
                    f"the simulator at {self.name} refused the reset (command {code}, result "
                    f"{ack.result}); set backend option sim_reset_command to its reset id "
                    "(31000 in the official example)")
            if time.monotonic() > end:
                seen = "no race status" if self.race is None else (
                    f"race start {self.race.race_start_boot_time_ms} ms, clock "
                    f"{self.race.sim_boot_time_ms} ms")
                if race_settled(before, self.race):
                    seen += "; it never reported armed (backend option arm=false if it has "
                    seen += "no arming)"
                raise IcarusUserError(
                    f"the simulator at {self.name} did not start a new race within "
                    f"{o.settle_timeout:g} s of the reset (command {code}; {seen}); check "
                    "backend option sim_reset_command, or raise settle_timeout")
            self.advance(idle)  # throttle down until GO (no false start)
        self._acks.pop(code, None)

    def command(self, command: np.ndarray, sequence: int = 0) -> None:
        """Send one CTBR command (ICARUS units) as SET_ATTITUDE_TARGET: the thrust through
        the throttle curve, the FRD rates times the sign and over the scale of each axis."""
        self.sent.append((time.monotonic(), np.array(command[:4], dtype=np.float64)))
        thrust = self.curve.throttle(command[0] / self.drone.max_collective_accel)
        rates = flip(command[1:4]) * self._rate_gain
        self.send(attitude_target(sequence, thrust, rates, self.options.rate_flag,
                                  (self.options.system, self.options.component)))

    def _need_pose(self) -> None:
        if self.pose is None and not self.pose_free:
            raise IcarusUserError(
                f"the simulator at {self.name} streams no pose (ODOMETRY, or "
                "LOCAL_POSITION_NED and ATTITUDE); the mavlink backend needs it (round-1 "
                "builds, `icarus sim-server` without --no-pose); docs/competition.md")

    def step(self, command: np.ndarray) -> None:
        """One control period under ``command``: lockstep (the answer marks its end) or
        the wall clock (paced by the peer's timestamps, misses counted)."""
        self._need_pose()
        self.stats.steps += 1
        self.advance(command)
        self._period_force = self._take_imu()

    def advance(self, command: np.ndarray) -> None:
        """One control period under ``command``, with or without a pose (the probe, the
        wait for a race start)."""
        if self.lockstep:
            sequence = self._next_sequence()
            self.command(command, sequence)
            self._wait(lambda: sequence in self._answered, self.options.request_timeout,
                       f"step {sequence} (SET_ATTITUDE_TARGET, lockstep)")
            self._keepalive(time.monotonic())
        else:
            self._step_wall_clock(command)

    def check_alive(self, now: float) -> None:
        """Raise ``LinkLost`` when telemetry or the heartbeat has stopped."""
        o = self.options
        if self.last_telemetry is not None and now - self.last_telemetry > o.telemetry_timeout:
            dropped = (f" ({self.stats.nonfinite} non-finite messages dropped)"
                       if self.stats.nonfinite else "")
            raise LinkLost(f"telemetry lost: no finite IMU or pose from {self.name} for "
                           f"{now - self.last_telemetry:.2f} s{dropped}")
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
        self._need_pose()
        p = self.pose
        if p is None:  # pose-free: the reset pose held, the IMU's rates and force
            return self._imu_state()
        force = self._period_force
        if force is None:  # before any IMU sample: as if held still
            force = world_to_body(quat_to_rotmat(p.quaternion[None]),
                                  np.array([[0.0, 0.0, GRAVITY]]))[0]
        q = p.quaternion / np.linalg.norm(p.quaternion)
        return DroneState(p.position[None].copy(), q[None].copy(), p.velocity[None].copy(),
                          p.rates[None].copy(), force[None].copy())


    def _imu_state(self) -> DroneState:
        """Without a pose: the reset pose held (the env's race logic sees no motion; the
        simulator's race status decides), the gyro as body rates, the period's force."""
        held = self._held.copy() if self._held is not None else DroneState.zeros(1)
        held.velocity[:] = 0.0
        if self.imu_last is not None:
            held.angular_velocity[0] = self.imu_last[2]
        force = self._period_force
        if force is None:
            force = np.array([0.0, 0.0, GRAVITY])
        return DroneState(held.position, held.quaternion, held.velocity,
                          held.angular_velocity, force[None].copy())
