"""The deployable observation over the bridge: the camera stream's corners and the IMU, no
pose.

``StreamObserver`` fills the same layout as ``icarus.observers.DeployableObserver`` (the
pilot cannot tell them apart) from what a round-two simulator sends: the IMU (the
backend's state carries HIGHRES_IMU, weighted by ``time_usec``), the pilot's last action,
the race status's active gate index for the course progress and target gate (the env's own
gate count when the simulator sends no race status), and the corners of the newest frame
``icarus.bridge.camera.FrameReceiver`` detected, with the frame before it as the previous
one and ``camera_age`` the newest frame's age on the peer's clock (capture to now: render,
transport, decode and detection, the wait for the control tick).

It also measures the latency budget of each frame, capture to the first command that acted
on it (``figures``): capture to its last chunk read, decode and detection, the wait until
that command was sent, and the command's trip (half the TIMESYNC round trip).
"""

from __future__ import annotations

import time

import numpy as np

from ..observation import DEPLOYABLE_GATES, layout_of
from .camera import DetectedFrame, FrameReceiver


class StreamObserver:
    """The deployable observation from the camera stream (one drone: the simulator's)."""

    def __init__(self, receiver: FrameReceiver, link, max_steps: int):
        self.receiver, self.link, self.max_steps = receiver, link, max_steps
        self.layout, self.dim = layout_of("deployable")
        self._empty = np.zeros((DEPLOYABLE_GATES, 4, 3))
        self.current: DetectedFrame | None = None
        self.previous: DetectedFrame | None = None
        self._reset_at = time.monotonic()
        self._acted: set[int] = set()  # frame ids a command has acted on
        self.latency: list[float] = []  # capture -> first command on the frame, s
        self.parts: dict[str, list[float]] = {"transport": [], "detection": [],
                                              "to_command": [], "command_trip": []}
        self.ages: list[float] = []  # the shown frame's age at each command, s
        self.first_frame_timeout = 1.0  # s a reset waits for a frame of the new race
        self.missed_first_frames = 0  # resets that got none in that time

    def _now(self, local: float) -> float:
        peer = self.link.peer_now(local)
        return local if peer is None else peer

    def reset(self, ids: np.ndarray) -> None:
        """A new race: forget the frames, then wait (up to ``first_frame_timeout`` s) for a
        frame captured after the reset, so the first observation shows the start, as the
        env's camera does at step 0."""
        self.current = self.previous = None
        self.receiver.reset()
        self._reset_at = now = time.monotonic()
        since = self._now(now)
        end = now + self.first_frame_timeout
        while time.monotonic() < end:
            frame = self.receiver.frame()
            if frame is not None and frame.capture >= since:
                self.current = frame
                return
            self.link.poll(0.005)
        self.missed_first_frames += 1

    def observe(self, readings, out: np.ndarray) -> np.ndarray:
        frame = self.receiver.frame()
        if frame is not None and (self.current is None
                                  or frame.frame_id != self.current.frame_id):
            self.previous, self.current = self.current, frame
        race, ta, rows = self.link.race, readings.track, readings.rows
        course_index = (readings.course_index if race is None
                        else np.full(len(rows), race.active_gate_index))
        now = time.monotonic()
        age = (now - self._reset_at if self.current is None
               else max(0.0, self._now(now) - self.current.capture))
        L = self.layout
        out[:, L["imu_specific_force"]] = readings.specific_force
        out[:, L["imu_gyro"]] = readings.gyro
        out[:, L["last_action"]] = readings.last_action
        out[:, L["course_progress"].start] = np.minimum(course_index / ta.course_length[rows],
                                                        1.0)
        out[:, L["time_fraction"].start] = np.minimum(readings.steps / self.max_steps, 1.0)
        out[:, L["target_gate_fraction"].start] = ((course_index % ta.num_gates[rows])
                                                   / ta.num_gates[rows])
        out[:, L["camera_age"].start] = age
        for name, f in (("gate0_corners", self.current), ("prev_gate0_corners", self.previous)):
            start = L[name].start
            features = self._empty if f is None else f.features
            out[:, start:start + features.size] = features.reshape(-1)
        return out

    def command_sent(self, sent: float) -> None:
        """The command the pilot chose on the current observation left at ``sent`` (local
        monotonic): its frame's latency, if it is the first command on that frame."""
        f = self.current
        if f is None:
            return
        stats = self.link.stats
        trip = stats.round_trip[-1] / 2 if stats.round_trip else 0.0
        at_peer = self._now(sent) + trip
        self.ages.append(at_peer - f.capture)
        if f.frame_id in self._acted:
            return
        self._acted.add(f.frame_id)
        if len(self._acted) > 4096:
            self._acted = {i for i in self._acted if i > f.frame_id - 1024}
        self.latency.append(at_peer - f.capture)
        self.parts["transport"].append(self._now(f.arrival) - f.capture)
        self.parts["detection"].append(f.ready - f.arrival)
        self.parts["to_command"].append(sent - f.ready)
        self.parts["command_trip"].append(trip)

    def figures(self) -> dict:
        """The camera's figures (ms; None where nothing was measured)."""
        from .client import percentile_ms

        def spread(values):
            return {"p50": percentile_ms(values, 50), "p99": percentile_ms(values, 99),
                    "max": percentile_ms(values, 100)}

        current = self.current
        return {
            **self.receiver.figures(),
            "frames_acted_on": len(self.latency),
            "resets_without_a_first_frame": self.missed_first_frames,
            "clock": None if current is None else (
                "mavlink" if current.on_peer_clock else "stream"),
            "capture_to_command_ms": spread(self.latency),
            "parts_ms": {k: spread(v) for k, v in self.parts.items()},
            "age_at_command_ms": spread(self.ages),
        }

    def close(self) -> None:
        self.receiver.close()
