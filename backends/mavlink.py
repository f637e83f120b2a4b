"""MAVLink backend: the simulator is a MAVLink v2 peer at a UDP address (the competition
simulator, or ``icarus sim-server`` on loopback).

A CTBR-in simulator: the command passes through as SET_ATTITUDE_TARGET (normalized thrust
through the simulator's throttle curve, body rates FRD with the teams' rad/s flag and the
per-axis signs and scales ``icarus probe`` measures, all options), and the state comes back
from the peer's pose messages (ODOMETRY, or LOCAL_POSITION_NED + ATTITUDE) and its IMU
(HIGHRES_IMU, weighted by ``time_usec``; non-finite samples dropped). NED/FRD is converted
at the boundary (``icarus.bridge.link``). It flies the simulator's one drone: ``num_envs``
must be 1. The defaults follow the competition's example client (docs/competition.md):
listen on 14550 for the simulator's HEARTBEAT, arm, SIM_RESET 31000 and wait for the new
race's GO; ``race_once`` (``icarus fly``) makes every reset after the first a no-op.

**Without pose** (the deployable observation): the client opens the camera port
(``camera_listen``, 5600) and the observation comes from the camera stream's detected gate
corners, the IMU and the race status (``icarus.bridge.camera_observer.StreamObserver``);
no ATTITUDE, LOCAL_POSITION_NED or ODOMETRY is needed or read by the pilot. The env's own
race logic then sees the reset pose held (no gate passes, no crash): the simulator's race
status decides the race, as ``icarus fly`` reads it.

Timing (docs/backends.md, section 6): **lockstep** when the peer accepts ICARUS's handshake
(``icarus sim-server --lockstep``: each step is answered by exactly one control period and
its telemetry, so determinism and the conformance checks hold), the **wall clock**
otherwise (each step sends the command and returns at the next control tick of the peer's
clock; a silent peer raises ``LinkLost``). Every request has a timeout that raises one line
naming the peer and what it did not answer. Options: ``MavlinkOptions``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from icarus.bridge.camera import FrameReceiver
from icarus.bridge.camera_observer import StreamObserver
from icarus.bridge.client import MavlinkOptions, PeerLink
from icarus.bridge.link import parse_address
from icarus.errors import IcarusUserError
from icarus.physics import Physics, PhysicsSpec
from icarus.state import DroneState


class MavlinkPhysics(Physics):
    """A MAVLink simulator as ICARUS physics; one drone, the simulator's."""

    backend_name = "mavlink"
    options_model = MavlinkOptions
    #: The simulator flies one drone: the conformance checks build one-drone envs.
    max_envs: ClassVar[int] = 1
    #: It needs a running peer: the contract tests skip it with this reason.
    requires_simulator: ClassVar[str] = (
        "needs a simulator: tests/test_bridge_mavlink.py runs `icarus check-backend mavlink` "
        "against `icarus sim-server --lockstep`")

    def __init__(self, spec: PhysicsSpec) -> None:
        super().__init__(spec)
        if spec.num_envs != 1:
            raise IcarusUserError(
                f"backend 'mavlink' flies the simulator's one drone, got num_envs="
                f"{spec.num_envs}; use num_envs=1 (one simulator per drone)")
        self.link: PeerLink | None = None
        self.link = PeerLink(spec.options, spec.drone, spec.control_hz, spec.seed)
        self._reset_count = 0
        self.stream: StreamObserver | None = None
        if spec.config is not None and spec.config.observation == "deployable":
            self._open_camera()

    def _open_camera(self) -> None:
        """The deployable observation from the camera stream and the IMU (no pose)."""
        link, spec = self.link, self.spec
        first = spec.track
        try:
            receiver = FrameReceiver(
                parse_address(spec.options.camera_listen, "camera_listen"),
                spec.config.camera, first.gates[0] if first is not None else None,
                peer_now=link.peer_now,
                active_gate=lambda: 0 if link.race is None else link.race.active_gate_index)
        except IcarusUserError:
            link.close()
            raise
        link.pose_free = True
        self.stream = StreamObserver(receiver.start(), link, spec.max_steps)

    def observer(self) -> StreamObserver | None:
        """Without pose, the camera stream's observer replaces the env's."""
        return self.stream

    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        self._reset_count += 1
        seed = int(self.spec.rng.integers(2**31 - 1))
        self.link.reset(state, seed)

    def step(self, command: np.ndarray) -> None:
        self.link.step(command[0])
        if self.stream is not None and self.link.sent:
            self.stream.command_sent(self.link.sent[-1][0])

    def state(self) -> DroneState:
        return self.link.state()

    def close(self) -> None:
        if getattr(self, "link", None) is not None:
            self.link.close()
