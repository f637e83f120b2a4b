"""MAVLink v2 over UDP: the sockets, the frame conversions and ICARUS's lockstep handshake.

Shared by the ``mavlink`` backend (the client), ``icarus sim-server`` (a loopback stand-in
for the competition simulator) and ``icarus fly`` (the real-time runner).

**Frames.** MAVLink is NED (world: x north, y east, z down) and FRD (body: x forward, y
right, z down); ICARUS is z-up with a FLU body (docs/conventions.md). The ICARUS world is
taken as x north, y west, z up, so every vector, world or body, converts by negating its y
and z (``flip``), a quaternion by negating its y and z components (``flip_quaternion``: the
rotation by pi about x on both sides), and Euler angles keep the roll and negate pitch and
yaw. Each conversion is its own inverse; they are applied at the boundary only.

**Ports** (the competition's, second-hand: docs/competition.md): the simulator owns its
sockets (MAVLink on 14560) and streams to the client's fixed port (14550) from boot; the
client listens there and answers whoever sent the HEARTBEAT (as pymavlink's ``udpin``).

**Lockstep handshake** (ICARUS's own; ``icarus sim-server`` implements it, the competition
simulator does not and is flown on the wall clock):

1. *Session*: the client sends ``COMMAND_LONG`` with ``command = SESSION_COMMAND`` (31010,
   MAV_CMD_USER_1), ``param1`` = its control rate (Hz), ``param2`` = 1 for lockstep (0 for
   wall clock), ``param3`` = a seed for the simulator's noise. The server answers
   ``COMMAND_ACK``: ``MAV_RESULT_ACCEPTED`` (``result_param2`` = its physics rate,
   ``progress`` = its ``FEATURE_*`` bits), or ``MAV_RESULT_DENIED`` with ``result_param2`` =
   a ``DENIED_*`` reason. Any other answer (a standard UNSUPPORTED, as PX4 and ArduPilot
   give an unknown command) or none means "not an ICARUS server": the wall clock.
   ``param1 = 0`` ends the session. A lockstep server keeps one simulated drone per client.
2. *Step*: a ``SET_ATTITUDE_TARGET`` whose ``time_boot_ms`` is the client's step counter is
   answered by exactly one control period of simulation (the physics steps of that period
   under that command: ``physics_hz / control_hz``, or the alternating count of
   ``DroneRacingEnv.native_steps`` when the rate does not divide), then that period's
   telemetry (HIGHRES_IMU samples, COLLISION samples, ACTUATOR_OUTPUT_STATUS, the pose
   messages, a HEARTBEAT each simulated second), and last the race-status ENCAPSULATED_DATA
   with ``seqnr = time_boot_ms mod 65536``: the marker that the period is complete.
3. *Reset*: with ``FEATURE_TELEPORT``, an ENCAPSULATED_DATA set-state packet
   (``codecs.SetState``) puts the drone in that state, restarts the race (it starts with
   the next command) and is answered with the telemetry of that state, the race status last
   with ``seqnr`` = the request id mod 65536. Without it (``--strict``), the simulator's own
   ``SIM_RESET`` and its race clock, as on the competition simulator.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from dataclasses import dataclass

import numpy as np

from ..errors import IcarusUserError

try:
    from pymavlink.dialects.v20 import common as mavlink
except ImportError as exc:  # pragma: no cover - pymavlink is a dependency
    raise IcarusUserError(
        "the MAVLink bridge needs pymavlink: pip install pymavlink (or pip install -e .)"
    ) from exc

SESSION_COMMAND = 31010  # MAV_CMD_USER_1: ICARUS's session request (lockstep handshake)
#: The simulator's reset (COMMAND_LONG), as teams' copies of the official example send it.
SIM_RESET_COMMAND = 31000
ARM_COMMAND = 400  # MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1 arms
ARMED_FLAG = 128  # HEARTBEAT base_mode: MAV_MODE_FLAG_SAFETY_ARMED
FEATURE_TELEPORT = 1  # session ACK progress bit: the server takes the set-state packet
#: The simulator's ports (second-hand: the official example's constants).
SIMULATOR_PORT = 14560
CLIENT_PORT = 14550
DENIED_REAL_TIME = 1  # the server runs on the wall clock: no lockstep
DENIED_LOCKSTEP = 2  # the server runs in lockstep: a wall-clock client would wait forever
DENIED_RATE = 3  # the control rate is above the server's physics rate
DENIED_BUSY = 4  # the server holds as many lockstep sessions as it takes
#: SET_ATTITUDE_TARGET type_mask: ignore the attitude quaternion (rates + thrust only).
ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
#: The teams' non-standard flag that makes the body rates rad/s ("bit 16": the field is 8
#: bits wide, so the value 16, bit 4, which MAVLink leaves unused).
RATES_RAD_S_FLAG = 16
#: HIGHRES_IMU fields_updated: accelerometer and gyro (x, y, z each), nothing else.
IMU_ACCEL_GYRO = 0b111111

_FLIP = np.array([1.0, -1.0, -1.0])


def flip(v: np.ndarray) -> np.ndarray:
    """NED <-> ICARUS world, FRD <-> FLU body: negate y and z (its own inverse)."""
    return np.asarray(v, dtype=np.float64) * _FLIP


def flip_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Scalar-first body-to-world quaternion, FRD/NED <-> FLU/ICARUS world."""
    return np.asarray(q_wxyz, dtype=np.float64) * np.array([1.0, 1.0, -1.0, -1.0])


def flip_euler(rpy: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (intrinsic Z-Y-X), NED/FRD <-> ICARUS/FLU: pitch and yaw negate."""
    return np.asarray(rpy, dtype=np.float64) * _FLIP


def parse_address(text: str, what: str = "address") -> tuple[str, int]:
    """``udp:HOST:PORT`` (or ``HOST:PORT``) -> (host, port), one-line errors."""
    body = text[4:] if text.startswith("udp:") else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise IcarusUserError(f"{what} {text!r}: expected udp:HOST:PORT, for example "
                              "udp:127.0.0.1:14550")
    return host, int(port)


def format_address(address: tuple[str, int]) -> str:
    return f"udp:{address[0]}:{address[1]}"


@dataclass
class Received:
    """One decoded message, who sent it and when it arrived (local monotonic clock, s)."""

    message: object
    sender: tuple[str, int]
    arrival: float


class MavlinkSocket:
    """A UDP socket that sends and receives MAVLink v2 messages (one datagram each)."""

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 0), system: int = 255,
                 component: int = 190):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise IcarusUserError(f"cannot listen on {format_address(bind)} ({exc}); pick "
                                  "another port") from None
        self.sock.setblocking(False)
        self.encoder = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.decoder = mavlink.MAVLink(None)
        self.decoder.robust_parsing = True
        self.bad = 0  # datagrams that did not decode

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, message, address: tuple[str, int]) -> None:
        """Pack and send one message; a peer that is gone is not an error here."""
        try:
            self.sock.sendto(message.pack(self.encoder), address)
        except OSError:
            pass

    def send_raw(self, data: bytes, address: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, address)
        except OSError:
            pass

    def receive(self, timeout: float, limit: int = 512) -> list[Received]:
        """Every message that arrives within ``timeout`` s (returns at the first batch, at
        most ``limit`` datagrams: a flood cannot keep the caller here)."""
        try:
            ready, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        except (OSError, ValueError):
            return []
        out: list[Received] = []
        if not ready:
            return out
        for _ in range(limit):
            try:
                data, sender = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from a peer that went away
                break
            arrival = time.monotonic()
            out += [Received(m, sender, arrival) for m in self.decode(data)]
        return out

    def decode(self, data: bytes) -> list:
        """The messages of one datagram. The decoder starts afresh for each, so a datagram
        whose length field lies costs itself only, never the datagrams after it."""
        d = self.decoder
        d.buf, d.buf_index, d.have_prefix_error = bytearray(), 0, False
        d.expected_length = mavlink.HEADER_LEN_V1 + 2
        try:
            messages = d.parse_buffer(data) or []
        except (mavlink.MAVError, struct.error, ValueError, IndexError):
            self.bad += 1
            return []
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        if len(good) < len(messages) or len(d.buf) > d.buf_index:  # bad or cut short
            self.bad += 1
        return good

    def close(self) -> None:
        self.sock.close()


def heartbeat(mav_type: int = mavlink.MAV_TYPE_GCS, armed: bool = False):
    """A HEARTBEAT of a ground station (the client) or of a quadrotor (the simulator)."""
    autopilot = (mavlink.MAV_AUTOPILOT_INVALID if mav_type == mavlink.MAV_TYPE_GCS
                 else mavlink.MAV_AUTOPILOT_GENERIC)
    return mavlink.MAVLink_heartbeat_message(mav_type, autopilot, ARMED_FLAG if armed else 0,
                                             0, mavlink.MAV_STATE_ACTIVE, 3)


def attitude_target(sequence: int, thrust: float, rates_frd: np.ndarray, rate_flag: int,
                    target: tuple[int, int] = (1, 1)):
    """SET_ATTITUDE_TARGET: body rates (rad/s, as sent) and normalized thrust [0, 1]."""
    return mavlink.MAVLink_set_attitude_target_message(
        sequence & 0xFFFFFFFF, target[0], target[1], ATTITUDE_IGNORE | rate_flag,
        [1.0, 0.0, 0.0, 0.0], float(rates_frd[0]), float(rates_frd[1]), float(rates_frd[2]),
        float(thrust))


def finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def same_endpoint(a: tuple[str, int], b: tuple[str, int]) -> bool:
    """Whether a socket bound to ``a`` would receive what is sent to ``b`` (same port, and
    the same host or a wildcard/loopback pair)."""
    local = {"127.0.0.1", "localhost", "0.0.0.0", ""}
    return a[1] == b[1] != 0 and (a[0] == b[0] or (a[0] in local and b[0] in local)
                                  or "0.0.0.0" in (a[0], b[0]))
