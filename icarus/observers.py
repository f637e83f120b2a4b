"""Observers: what a pilot reads, one class per observation family behind one protocol.

The env core measures the sensors once per step (``Readings``: the state of the rows
asked for, the IMU as the pilot's sensors give it, race progress and step counts) and
hands them to its observer, which fills the pilot's named layout
(``icarus.observation.LAYOUTS``). Two observers ship:

- ``StateObserver`` for the 39-D state views ``race39``, ``gate_frame`` and
  ``gate_pose`` (``gate_frame``/``gate_pose`` are position-free: the pose relative to
  the last gate passed);
- ``DeployableObserver`` for ``deployable``: IMU, last action, race status and the gate
  corners of camera frames at the camera rate, shown ``latency`` after capture.

Adding an observation is a layout table in ``observation.py``, an observer here (or a
``StateObserver`` kind) and its name in ``make_observer`` (docs/architecture.md,
"Adding an observation").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .camera import corner_features
from .observation import (
    DEPLOYABLE_GATES,
    DEPLOYABLE_LAYOUT,
    LOOKAHEAD_GATES,
    POSITION_FREE,
    STATE_OBSERVATIONS,
    build_observation,
    fill_gate_pose,
    gate_frame_view,
    layout_of,
)
from .race import lookahead_gates
from .state import DroneState


@dataclass
class Readings:
    """One step's inputs to an observer, for the env rows ``rows`` (arrays in that order)."""

    rows: np.ndarray  # (n,) env indices
    state: DroneState  # the rows' true state
    rotmat: np.ndarray  # (n, 3, 3) body -> world
    rpy: np.ndarray | None  # (n, 3) roll, pitch, yaw (None: the observer computes them)
    specific_force: np.ndarray  # (n, 3) body frame, as the IMU reads it (noise, bias)
    gyro: np.ndarray  # (n, 3) body frame, as the IMU reads it
    course_index: np.ndarray  # (n,) gate passages so far
    steps: np.ndarray  # (n,) control steps into the episode
    last_action: np.ndarray  # (n, 4)
    track: Any  # the env's TrackBatch (all rows; index it with ``rows``)
    env_tracks: list  # the Track each env flies (for rendered frames)
    camera_rng: np.random.Generator  # the camera's stream (corner noise, dropouts)


class Observer(Protocol):
    """What the env core needs of an observer."""

    dim: int
    layout: dict[str, slice]

    def reset(self, ids: np.ndarray) -> None:
        """Envs ``ids`` start a new episode (clear what the observer holds for them)."""

    def observe(self, readings: Readings, out: np.ndarray) -> np.ndarray:
        """Fill ``out`` (len(rows), dim) from ``readings``; returns it."""


def gate_frames(track: Any, rows: np.ndarray, course_index: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(origin (n, 3), heading (n,)) of each env's gate frame: the last gate it passed,
    or its track's start pose before the first."""
    origin = track.start_position[rows].copy()
    heading = track.start_yaw[rows].copy()
    passed = course_index > 0
    if passed.any():
        r = rows[passed]
        last = (course_index[passed] - 1) % track.num_gates[r]
        origin[passed] = track.centers[r, last]
        normal = track.normals[r, last]
        heading[passed] = np.arctan2(normal[:, 1], normal[:, 0])
    return origin, heading


class StateObserver:
    """The 39-D state observations (``race39``, ``gate_frame``, ``gate_pose``)."""

    def __init__(self, kind: str, max_steps: int):
        if kind not in STATE_OBSERVATIONS:
            raise ValueError(f"{kind!r} is not a state observation ({STATE_OBSERVATIONS})")
        self.kind = kind
        self.max_steps = max_steps
        self.layout, self.dim = layout_of(kind)

    def reset(self, ids: np.ndarray) -> None:
        """A state view holds nothing between steps."""

    def observe(self, readings: Readings, out: np.ndarray) -> np.ndarray:
        from .state import quat_to_euler

        r, s, ta = readings, readings.state, readings.track
        rows, course_index = r.rows, r.course_index
        rpy = quat_to_euler(s.quaternion) if r.rpy is None else r.rpy
        ahead = lookahead_gates(course_index, ta.course_length[rows], ta.num_gates[rows],
                                LOOKAHEAD_GATES)
        position, velocity = s.position, s.velocity
        if self.kind in POSITION_FREE:
            position, velocity, rpy = gate_frame_view(position, velocity, rpy,
                                                      *gate_frames(ta, rows, course_index))
        build_observation(
            out, position=position, velocity=velocity, rotmat=r.rotmat, rpy=rpy,
            angular_velocity=s.angular_velocity, specific_force_body=r.specific_force,
            gyro_body=r.gyro,
            lookahead_offsets=ta.centers[rows[:, None], ahead] - s.position[:, None, :],
            velocity_world=s.velocity,
            course_progress=np.minimum(course_index / ta.course_length[rows], 1.0),
            time_fraction=np.minimum(r.steps / self.max_steps, 1.0),
            target_gate_fraction=(course_index % ta.num_gates[rows]) / ta.num_gates[rows],
        )
        if self.kind == "gate_pose":
            fill_gate_pose(out, r.rotmat, ta.normals[rows[:, None], ahead[:, :2]],
                           2.0 * ta.half_size[rows[:, None], ahead[:, :2]])
        return out


class DeployableObserver:
    """The deployable observation: frames at the camera rate, held between frames, shown
    ``latency`` after capture (both rounded to control periods; the frame clock restarts
    with each episode). Corners come from the camera model, or from rendered frames when
    ``frame_source`` is set (``[env.camera] source = "frames"``)."""

    def __init__(self, camera: Any, num_envs: int, control_hz: int, max_steps: int):
        self.camera, self.control_hz, self.max_steps = camera, control_hz, max_steps
        self.control_dt = 1.0 / control_hz
        self.layout, self.dim = layout_of("deployable")
        self.latency_steps = int(round(camera.latency * control_hz))
        ring = self.latency_steps + 1
        self._shown = np.zeros((num_envs, 2, DEPLOYABLE_GATES, 4, 3))  # current, previous
        self._shown_age = np.zeros(num_envs)
        self._captured = np.zeros((num_envs, ring, DEPLOYABLE_GATES, 4, 3))
        self.frame_source = None  # a camera.frames.RenderedCorners, for source = "frames"

    def reset(self, ids: np.ndarray) -> None:
        self._shown[ids] = 0.0
        self._shown_age[ids] = 0.0
        if self.frame_source is not None:
            self.frame_source.reset(ids)

    def close(self) -> None:
        if self.frame_source is not None:
            self.frame_source.close()

    def frame_step(self, steps: np.ndarray) -> np.ndarray:
        """Whether a camera frame is captured at each env's control step ``steps``."""
        rate = self.camera.rate_hz / self.control_hz
        return (steps == 0) | (np.floor(steps * rate) > np.floor((steps - 1) * rate))

    def observe(self, readings: Readings, out: np.ndarray) -> np.ndarray:
        r, s, ta, cam = readings, readings.state, readings.track, self.camera
        rows, course_index, steps = r.rows, r.course_index, r.steps
        ahead = lookahead_gates(course_index, ta.course_length[rows], ta.num_gates[rows],
                                DEPLOYABLE_GATES)
        rr = rows[:, None]
        centers, lat, up = ta.centers[rr, ahead], ta.laterals[rr, ahead], ta.ups[rr, ahead]
        half = ta.half_size[rr, ahead][..., None, None]
        signs = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        corners = (centers[:, :, None] + half * (signs[None, None, :, :1] * lat[:, :, None]
                                                 + signs[None, None, :, 1:] * up[:, :, None]))
        rel = corners - s.position[:, None, None, :]
        body = np.einsum("nji,ngcj->ngci", r.rotmat, rel)
        features = corner_features(body, cam, r.camera_rng)  # (n, G, 4, 3)
        if self.frame_source is not None:  # the frames captured now, from pixels
            capture = np.flatnonzero(self.frame_step(steps))
            if capture.size:
                ids_now = rows[capture]
                features[capture] = self.frame_source(
                    ids_now, [r.env_tracks[i] for i in ids_now], s.position[capture],
                    s.quaternion[capture], course_index[capture])
        lat_steps = self.latency_steps
        ring = lat_steps + 1
        self._captured[rows, steps % ring] = features
        shown_step = steps - lat_steps
        new = (shown_step >= 0) & self.frame_step(np.maximum(shown_step, 0))
        if new.any():
            got = rows[new]
            self._shown[got, 1] = self._shown[got, 0]
            self._shown[got, 0] = self._captured[got, shown_step[new] % ring]
            self._shown_age[got] = 0.0
        self._shown_age[rows[~new]] += self.control_dt
        L = DEPLOYABLE_LAYOUT
        out[:, L["imu_specific_force"]] = r.specific_force
        out[:, L["imu_gyro"]] = r.gyro
        out[:, L["last_action"]] = r.last_action
        out[:, L["course_progress"].start] = np.minimum(course_index / ta.course_length[rows],
                                                        1.0)
        out[:, L["time_fraction"].start] = np.minimum(steps / self.max_steps, 1.0)
        out[:, L["target_gate_fraction"].start] = ((course_index % ta.num_gates[rows])
                                                   / ta.num_gates[rows])
        out[:, L["camera_age"].start] = self._shown_age[rows] + lat_steps * self.control_dt
        out[:, L["gate0_corners"].start:L["gate1_corners"].stop] = (
            self._shown[rows, 0].reshape(len(rows), -1))
        out[:, L["prev_gate0_corners"].start:L["prev_gate1_corners"].stop] = (
            self._shown[rows, 1].reshape(len(rows), -1))
        return out


def make_observer(config: Any, num_envs: int, max_steps: int) -> Observer:
    """The observer of ``config.observation`` (an ``EnvConfig``)."""
    if config.observation == "deployable":
        return DeployableObserver(config.camera, num_envs, config.control_hz, max_steps)
    if config.state_source == "estimate":  # the state view on the filter's state
        from .estimation.observer import EstimatingObserver

        return EstimatingObserver(StateObserver(config.observation, max_steps), config,
                                  num_envs, max_steps)
    return StateObserver(config.observation, max_steps)
