"""The simulated drone of ``icarus sim-server``: one ICARUS env stepped a physics tick at a
time, its race and its telemetry, and how it reads a command.

Two readings of the competition's conventions (docs/competition.md):

- **ICARUS** (the default): rates in rad/s whatever the type_mask, the race starts with the
  first command after a reset, no arming, ICARUS's teleport accepted, 500 Hz physics.
- **strict** (``--strict``): the competition simulator as the official example and teams'
  notes describe it, read independently of the client: 120 Hz physics; rates are rad/s
  only with the type_mask flag 16, else the legacy normalized reading (about -2.5x); its
  own roll/pitch/yaw signs, rate-loop gains and throttle curve; commands act only while
  armed (MAV_CMD_COMPONENT_ARM_DISARM; a reset disarms); after a SIM_RESET (31000) the
  race start reads -1 for ``settle_time`` s, then a start ``countdown`` s ahead of the
  clock is announced; the drone is held on its pad until then, and throttle above
  ``false_start_throttle`` before it is a false start (the race never finishes).

Both keep the example's race clock: ``race_finish_time_ns`` in ns since boot,
``last_gate_race_time`` in whole seconds of race time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from ..errors import IcarusUserError
from ..race import gate_events
from ..state import GRAVITY, DroneState, euler_to_quat, quat_to_euler, quat_to_rotmat, world_to_body
from .codecs import RaceStatus, SetState
from .link import (
    CLIENT_PORT,
    IMU_ACCEL_GYRO,
    RATES_RAD_S_FLAG,
    SIM_RESET_COMMAND,
    SIMULATOR_PORT,
    flip,
    flip_euler,
    flip_quaternion,
    heartbeat,
    mavlink,
)
from .throttle import ThrottleCurve

_NAN21 = [math.nan] + [0.0] * 20  # MAVLink: a NaN first element means "covariance unknown"


@dataclass
class ServerConfig:
    """What ``icarus sim-server`` simulates and sends (SI units, rates in Hz)."""

    backend: str = "mujoco"
    drone: str = "racer"
    track: str = "straight-3"
    host: str = "127.0.0.1"
    port: int = SIMULATOR_PORT
    client_host: str | None = None  # where it streams unprompted (default: host, or loopback)
    client_port: int = CLIENT_PORT  # 0: nowhere; answer only the clients heard
    strict: bool = False
    lockstep: bool = False
    duration: float | None = None  # s of wall clock; None: until stopped
    physics_hz: int | None = None  # None: 120 strict (the official rate), else 500
    imu_hz: float = 60.0
    imu_jitter: float = 0.3  # each IMU interval is (1 +- U(jitter)) / imu_hz
    pose: bool = True  # stream ATTITUDE, LOCAL_POSITION_NED and ODOMETRY (round 1)
    pose_hz: float = 120.0
    actuator_hz: float = 50.0
    race_status_hz: float = 20.0
    camera: Literal["off", "blank", "render"] = "off"
    camera_port: int = 5600
    camera_hz: float = 30.0
    roll_sign: int = 1  # the simulator's rate signs relative to FRD (rad/s flag set)
    pitch_sign: int = 1
    yaw_sign: int = 1
    rate_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # achieved / commanded rate
    legacy_rate_scale: float = -2.5  # strict, no rad/s flag: rad/s per unit of command
    hover_throttle: float | None = None  # the throttle curve (None: linear)
    throttle_table: list[tuple[float, float]] | None = None
    sim_reset_command: int = SIM_RESET_COMMAND
    settle_time: float = 3.5  # strict: s of race start -1 after a reset
    countdown: float = 1.0  # strict: s the race start is announced ahead of the clock
    false_start_throttle: float = 0.05
    seed: int = 0
    mute_after: float | None = None  # s of race time: then send nothing (a failsafe test)
    nan_after: float | None = None  # s of race time: then NaN telemetry (a failsafe test)
    log: Path | None = None  # CSV of the true state at 100 Hz (ICARUS frames)
    reset_delay: float = 0.0  # ICARUS mode: s its SIM_RESET blocks (as a busy simulator)

    def __post_init__(self) -> None:
        if self.physics_hz is None:
            self.physics_hz = 120 if self.strict else 500

    def check(self) -> None:
        """One-line errors for values a user gave."""
        for name in ("port", "client_port"):
            if not 0 <= getattr(self, name) < 65536:
                raise IcarusUserError(f"--{name.replace('_', '-')} {getattr(self, name)}: use "
                                      "1-65535 (0: any free port / none)")
        if self.physics_hz < 50 or self.physics_hz > 2000:
            raise IcarusUserError(f"--physics-hz {self.physics_hz}: use 50-2000")
        for name in ("imu_hz", "pose_hz", "camera_hz"):
            value = getattr(self, name)
            if not 0 < value <= self.physics_hz:
                raise IcarusUserError(f"--{name.replace('_', '-')} {value}: use a rate above 0 "
                                      f"and at most --physics-hz ({self.physics_hz})")
        if not 0 <= self.imu_jitter < 1:
            raise IcarusUserError(f"--imu-jitter {self.imu_jitter}: use 0 <= jitter < 1")
        for name in ("roll_sign", "pitch_sign", "yaw_sign"):
            if getattr(self, name) not in (-1, 1):
                raise IcarusUserError(f"--{name.replace('_', '-')} {getattr(self, name)}: use "
                                      "1 or -1")
        if any(not (0.05 <= abs(g) <= 20) for g in self.rate_scale):
            raise IcarusUserError(f"--rate-scale {self.rate_scale}: each 0.05-20 in size")
        if self.duration is not None and self.duration <= 0:
            raise IcarusUserError(f"--duration {self.duration}: give a positive time in s")
        for name in ("settle_time", "countdown"):
            if not 0 <= getattr(self, name) <= 60:
                raise IcarusUserError(f"--{name.replace('_', '-')} {getattr(self, name)}: use "
                                      "0-60 s")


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


def period_ticks(physics_hz: int, control_hz: int, k: int) -> int:
    """Physics ticks of control period ``k``: ``floor((k+1) r) - floor(k r)``, ``r =
    physics_hz / control_hz`` (120 Hz under 50 Hz commands: 2, 2, 3, 2, 3), as
    ``DroneRacingEnv.native_steps`` schedules a simulator with a rate of its own."""
    r = physics_hz / control_hz
    return int(math.floor((k + 1) * r + 1e-9) - math.floor(k * r + 1e-9))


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
        self.curve = ThrottleCurve.build(self.drone.max_collective_accel, cfg.hover_throttle,
                                         cfg.throttle_table)
        self.signs = np.array([cfg.roll_sign, cfg.pitch_sign, cfg.yaw_sign], dtype=np.float64)
        self.tick_ns = int(round(1e9 / cfg.physics_hz))
        self.control_hz = control_hz
        self.period = 0  # lockstep: control periods done
        self.time_ns = 0
        self.ids = np.array([0])
        self._streams(seed)
        self.messages_sent = 0
        self.command = np.zeros(4)
        self.last_heard = time.monotonic()
        self.armed = not cfg.strict
        self.false_start = False
        self.ignored_commands = 0  # strict: commands before the start or while disarmed
        start = DroneState.zeros(1)
        start.position[0] = self.track.start_position[0]
        start.quaternion[:] = euler_to_quat(np.array([[0.0, 0.0, self.track.start_yaw[0]]]))
        self.start = start
        self.race_start_ms = -1
        self.teleport(start, seed)
        if cfg.strict:
            self.sim_reset()  # boots as after a reset: settling, then the countdown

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
        self.waiting = True  # held here until the race starts
        self.course_index = 0
        self.finish_ns = -1
        self.last_gate_s = -1
        self.touching = False
        self.contacts = 0
        self.contact_id = 1002
        self.command = np.zeros(4)
        if seed is not None:
            self._streams(seed)
        self.race_start_ms = -1
        self.go_ns: int | None = None  # strict: when the race starts (None: not announced)

    def sim_reset(self) -> None:
        """The simulator's own reset: back to the start pose, the race clock restarted
        (strict: settling, then a countdown; disarmed)."""
        self.teleport(self.start)
        self.false_start = False
        if self.cfg.strict:
            self.armed = False
            self.settled_ns = self.time_ns + int(self.cfg.settle_time * 1e9)
            go_ms = math.ceil((self.settled_ns + self.cfg.countdown * 1e9) / 1e6)
            self.go_ns = go_ms * 1_000_000  # on a ms: the clock reads it only once it is GO

    def summary(self) -> dict:
        """What this drone's race came to (for a test or a log)."""
        return {"false_start": self.false_start, "ignored_commands": self.ignored_commands,
                "gates": self.course_index, "finished": self.finish_ns >= 0,
                "armed": self.armed}

    def arm(self, on: bool) -> None:
        self.armed = bool(on)

    def decode(self, message) -> np.ndarray | None:
        """SET_ATTITUDE_TARGET -> ICARUS CTBR (thrust m/s^2, FLU rad/s); None if not finite."""
        raw = np.array([message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate])
        if not (np.isfinite(raw).all() and math.isfinite(message.thrust)):
            return None
        if self.cfg.strict and not message.type_mask & RATES_RAD_S_FLAG:
            rates = raw * self.cfg.legacy_rate_scale  # the legacy, normalized reading
        else:
            rates = raw * self.signs
        rates = rates * np.asarray(self.cfg.rate_scale)
        limit = np.asarray(self.drone.max_body_rate)
        rates_flu = np.clip(flip(rates), -limit, limit)
        thrust = self.curve.fraction(message.thrust) * self.drone.max_collective_accel
        return np.concatenate([[thrust], rates_flu])

    def set_command(self, command: np.ndarray, throttle: float = 0.0) -> None:
        """A CTBR command in ICARUS units; starts an ICARUS race. Strict: ignored before the
        start (throttle up then is a false start) and while disarmed."""
        if self.cfg.strict:
            if self.waiting or not self.armed:
                self.ignored_commands += 1
                if self.waiting and throttle > self.cfg.false_start_throttle:
                    self.false_start = True
                return
            self.command = command
            return
        self.command = command
        if self.waiting:
            self.waiting = False
            self.race_start_ns = self.time_ns
            self.race_start_ms = self.time_ns // 1_000_000

    def _strict_clock(self) -> None:
        if self.go_ns is None:
            return
        if self.time_ns >= self.settled_ns:
            self.race_start_ms = self.go_ns // 1_000_000  # announced ahead of the clock
        if self.waiting and self.time_ns >= self.go_ns:  # GO from the tick the clock reads it
            self.waiting = False
            self.race_start_ns = self.go_ns

    def tick(self) -> list:
        """One physics step; returns the telemetry due on the simulated clock."""
        if self.cfg.strict:
            self._strict_clock()
        if not self.waiting:
            prev = self.state
            command = self.command if self.armed else np.zeros(4)
            self.env.physics_step(command[None])
            state = self.env.physics_state()
            if state.specific_force is not None:
                self.specific_force = state.specific_force[0]
            else:  # the backend reports none: the velocity change, in the body frame
                accel = (state.velocity[0] - prev.velocity[0]) * self.cfg.physics_hz
                self.specific_force = world_to_body(
                    quat_to_rotmat(state.quaternion), (accel + [0.0, 0.0, GRAVITY])[None])[0]
            target = np.array([self.course_index % int(self.track.num_gates[0])])
            passed, frame_hit = gate_events(prev.position, state.position, self.track, target,
                                            radius=self.drone.collision_radius,
                                            depth=self.env.config.gate_depth)
            self.time_ns += self.tick_ns
            race_ns = self.time_ns - self.race_start_ns
            if passed[0] and self.finish_ns < 0:
                self.course_index += 1
                self.last_gate_s = race_ns // 1_000_000_000
                if self.course_index >= int(self.track.course_length[0]) \
                        and not self.false_start:
                    self.finish_ns = self.time_ns  # since boot, as the example reads it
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
            self.contact_id = 1001 if frame_hit[0] else 1002  # gate, environment
            self.touching = touching
            self.state = state
        else:
            self.time_ns += self.tick_ns
            if self.cfg.strict:  # the telemetry of this tick already says GO: so does the drone
                self._strict_clock()
        return self.timed_messages()

    def advance_period(self) -> list:
        """One lockstep control period (``period_ticks``), its telemetry."""
        ticks = period_ticks(self.cfg.physics_hz, self.control_hz or self.cfg.physics_hz,
                             self.period)
        self.period += 1
        out = []
        for _ in range(ticks):
            out += self.tick()
        return out

    # --- telemetry --------------------------------------------------------------------

    @property
    def time_usec(self) -> int:
        return self.time_ns // 1000

    def race_seconds(self) -> float | None:
        return None if self.waiting else (self.time_ns - self.race_start_ns) / 1e9

    def _poisoned(self) -> bool:
        after, t = self.cfg.nan_after, self.race_seconds()
        return after is not None and t is not None and t >= after

    def timed_messages(self) -> list:
        """The streams due now: IMU, collisions, heartbeat; on the wall clock also the pose,
        actuators, race status and TIMESYNC (lockstep replies carry those at the end)."""
        now = self.time_ns
        out = []
        if self.heartbeat.due(now):
            out.append(heartbeat(mavlink.MAV_TYPE_QUADROTOR, self.armed))
        if self.imu.due(now):
            out.append(self.imu_message())
        if self.touching and self.collision.due(now):
            out.append(mavlink.MAVLink_collision_message(
                mavlink.MAV_COLLISION_SRC_ADSB, self.contact_id,
                mavlink.MAV_COLLISION_ACTION_NONE, mavlink.MAV_COLLISION_THREAT_LEVEL_HIGH,
                0.0, 0.0, 0.0))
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
        nan = math.nan
        acc = flip(self.specific_force)
        gyro = flip(self.state.angular_velocity[0])
        if self._poisoned():
            acc, gyro = np.full(3, nan), np.full(3, nan)
        return mavlink.MAVLink_highres_imu_message(
            self.time_usec, *acc, *gyro, 0.0, 0.0, 0.0, nan, nan, nan, nan, IMU_ACCEL_GYRO)

    def pose_messages(self) -> list:
        s = self.state
        position = flip(s.position[0])
        velocity = flip(s.velocity[0])
        q = flip_quaternion(s.quaternion[0])
        rates = flip(s.angular_velocity[0])
        rpy = flip_euler(quat_to_euler(s.quaternion)[0])
        if self._poisoned():
            position = velocity = rates = rpy = np.full(3, math.nan)
            q = np.full(4, math.nan)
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
                          self.course_index, self.last_gate_s)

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
        """A 640x360 JPEG: blank, or the course from the drone's camera (``icarus.camera.render``:
        MuJoCo offscreen, the gates' orange frames on a dark ground)."""
        from ..camera import CameraConfig
        from ..camera.render import CourseRenderer, encode_jpeg

        cam = CameraConfig()
        if self.cfg.camera == "render":
            if self._renderer is None:  # made here: its OpenGL context is this thread's
                self._renderer = CourseRenderer(self.env.track, cam)
            image = self._renderer(self.state.position[0], self.state.quaternion[0])
        else:
            image = np.full((cam.height, cam.width, 3), (10, 10, 14), dtype=np.uint8)
        return encode_jpeg(image, quality=70)


def state_from(packet: SetState) -> DroneState | None:
    """The teleport target of a set-state packet; None if any field is not finite."""
    values = np.array([*packet.position_ned, *packet.quaternion_ned, *packet.velocity_ned,
                       *packet.rates_frd])
    q = flip_quaternion(np.array(packet.quaternion_ned))
    if not np.isfinite(values).all() or not np.linalg.norm(q) > 1e-6:
        return None
    return DroneState(flip(packet.position_ned)[None], (q / np.linalg.norm(q))[None],
                      flip(packet.velocity_ned)[None], flip(packet.rates_frd)[None])
