"""The 39-D observation and its layout table.

``OBS_LAYOUT`` maps each named part of the observation to its slice; tests,
docs and policies index by name, never by bare numbers. Values are in SI
units and frames as listed, unscaled: a gate 3 m straight ahead of a level
drone reads ``[3, 0, 0]``. Scaling for the network is done by the trainer's
running observation normalization (``VecNormalize``), so a policy file
carries its own statistics and the raw observation stays readable.

Lookahead: slots 0..2 hold the target gate and the two after it. Past the
last gate of the course the slots repeat the last gate; on lapped tracks
they wrap to the first gate of the next lap. Gates are static, so each
slot's relative velocity is the drone's velocity negated, in the body frame.
"""

from __future__ import annotations

import numpy as np

from .state import world_to_body

LOOKAHEAD_GATES = 3

OBS_LAYOUT: dict[str, slice] = {
    "position": slice(0, 3),  # world, m
    "velocity": slice(3, 6),  # world, m/s
    "rpy": slice(6, 9),  # roll, pitch, yaw, rad
    "angular_velocity": slice(9, 12),  # body, rad/s
    "imu_specific_force": slice(12, 15),  # body, m/s^2; +9.81 on z at hover
    "imu_gyro": slice(15, 18),  # body, rad/s
    "gate0_rel_position": slice(18, 21),  # body, m
    "gate0_rel_velocity": slice(21, 24),  # body, m/s
    "gate1_rel_position": slice(24, 27),
    "gate1_rel_velocity": slice(27, 30),
    "gate2_rel_position": slice(30, 33),
    "gate2_rel_velocity": slice(33, 36),
    "course_progress": slice(36, 37),  # gates passed / course length, [0, 1]
    "time_fraction": slice(37, 38),  # elapsed / episode time limit, [0, 1]
    "target_gate_fraction": slice(38, 39),  # target gate index / number of gates, [0, 1)
}
OBS_DIM = 39

# What each slot means, for docs and `icarus` listings.
OBS_DESCRIPTION: dict[str, str] = {
    "position": "position, world frame (m)",
    "velocity": "linear velocity, world frame (m/s)",
    "rpy": "roll, pitch, yaw, intrinsic Z-Y-X (rad)",
    "angular_velocity": "angular velocity, body frame (rad/s)",
    "imu_specific_force": "accelerometer: specific force, body frame (m/s^2)",
    "imu_gyro": "gyroscope, body frame (rad/s)",
    **{
        f"gate{k}_rel_{kind}": f"gate {k} ahead: {kind} relative to the drone, body frame"
        for k in range(LOOKAHEAD_GATES)
        for kind in ("position", "velocity")
    },
    "course_progress": "gate passages so far / course length",
    "time_fraction": "elapsed time / episode time limit",
    "target_gate_fraction": "index of the target gate / number of gates",
}


def build_observation(
    out: np.ndarray,
    position: np.ndarray,
    velocity: np.ndarray,
    rotmat: np.ndarray,
    rpy: np.ndarray,
    angular_velocity: np.ndarray,
    specific_force_body: np.ndarray,
    gyro_body: np.ndarray,
    lookahead_offsets: np.ndarray,
    velocity_world: np.ndarray,
    course_progress: np.ndarray,
    time_fraction: np.ndarray,
    target_gate_fraction: np.ndarray,
) -> np.ndarray:
    """Fill ``out`` (N, 39) float32 in place and return it.

    ``lookahead_offsets`` is (N, 3, 3): the next three gate centres minus the drone's
    position, world frame. ``position``, ``velocity`` and ``rpy`` go into their slots as
    given (world values, or the gate-frame view of ``gate_frame_view``).
    """
    L = OBS_LAYOUT
    out[:, L["position"]] = position
    out[:, L["velocity"]] = velocity
    out[:, L["rpy"]] = rpy
    out[:, L["angular_velocity"]] = angular_velocity
    out[:, L["imu_specific_force"]] = specific_force_body
    out[:, L["imu_gyro"]] = gyro_body
    rel_pos = world_to_body(rotmat, lookahead_offsets)  # (N, 3, 3)
    rel_vel = world_to_body(rotmat, -velocity_world)
    for k in range(LOOKAHEAD_GATES):
        out[:, L[f"gate{k}_rel_position"]] = rel_pos[:, k]
        out[:, L[f"gate{k}_rel_velocity"]] = rel_vel
    out[:, 36] = course_progress
    out[:, 37] = time_fraction
    out[:, 38] = target_gate_fraction
    return out


# --- gate_pose: the gate-frame view plus where the gates ahead face and how large they are --

#: ``gate_pose`` keeps the 39-D size and every slot of ``gate_frame`` but two that repeat
#: the drone's velocity: ``gate1_rel_velocity`` and ``gate2_rel_velocity`` (the same vector
#: as ``gate0_rel_velocity``, which stays: the body-frame velocity) carry the target gate's
#: and the next gate's passage direction in the body frame, scaled to the gate's inner
#: opening in metres. With centres alone a pitched gate, the side a split-S gate is passed
#: from and a 0.8 m opening look like any other gate. (A first layout that gave up the
#: body-frame velocity as well trained far worse: docs/results.md, "The generalist".)
GATE_POSE_LAYOUT: dict[str, slice] = {
    **{k: v for k, v in OBS_LAYOUT.items()
       if k not in ("gate1_rel_velocity", "gate2_rel_velocity")},
    "gate0_passage": slice(27, 30),  # body frame: unit passage direction x opening, m
    "gate1_passage": slice(33, 36),  # the same for the gate after the target
}

GATE_POSE_DESCRIPTION: dict[str, str] = {
    **{k: v for k, v in OBS_DESCRIPTION.items()
       if k not in ("gate1_rel_velocity", "gate2_rel_velocity")},
    "position": "position in the frame of the last passed gate (x, y), altitude (z), m",
    "velocity": "linear velocity in the frame of the last passed gate (m/s)",
    "rpy": "roll, pitch, and yaw relative to the last passed gate's heading (rad)",
    "gate0_rel_velocity": "the drone's velocity negated, body frame (m/s)",
    "gate0_passage": "target gate's passage direction, body frame, its length the gate's "
                     "inner opening (m)",
    "gate1_passage": "the same for the next gate",
}


def fill_gate_pose(out: np.ndarray, rotmat: np.ndarray, normals: np.ndarray,
                   openings: np.ndarray) -> np.ndarray:
    """Overwrite the ``gate_pose`` slots of a filled gate-frame observation ``out`` (N, 39):
    ``normals`` (N, 2, 3) the unit passage directions (world frame) of the target gate and
    the next, ``openings`` (N, 2) their inner openings, m."""
    L = GATE_POSE_LAYOUT
    body = world_to_body(rotmat, normals) * openings[:, :, None]
    out[:, L["gate0_passage"]] = body[:, 0]
    out[:, L["gate1_passage"]] = body[:, 1]
    return out


def gate_frame_view(
    position: np.ndarray, velocity: np.ndarray, rpy: np.ndarray, origin: np.ndarray,
    heading: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and attitude in a level frame at ``origin`` turned by ``heading``
    (the last passed gate, for the ``gate_frame`` observation).

    x, y of the position are relative to the origin along the frame's axes; z stays the
    altitude above the ground, which is an obstacle wherever the track stands. Velocity is
    rotated into the frame; roll and pitch are unchanged (gravity is the same everywhere),
    yaw is relative to the heading, wrapped to (-pi, pi]. Moving the whole world in the
    horizontal plane and turning it about the vertical leaves all three unchanged.
    """
    c, s = np.cos(heading), np.sin(heading)
    d = position - origin
    local = np.empty_like(position)
    local[:, 0] = c * d[:, 0] + s * d[:, 1]
    local[:, 1] = -s * d[:, 0] + c * d[:, 1]
    local[:, 2] = position[:, 2]
    vel = np.empty_like(velocity)
    vel[:, 0] = c * velocity[:, 0] + s * velocity[:, 1]
    vel[:, 1] = -s * velocity[:, 0] + c * velocity[:, 1]
    vel[:, 2] = velocity[:, 2]
    att = rpy.copy()
    att[:, 2] = np.pi - np.mod(np.pi - (rpy[:, 2] - heading), 2 * np.pi)
    return local, vel, att


# --- the deployable observation: what a competition pilot gets without pose --------------

DEPLOYABLE_GATES = 2  # gates whose corners the camera features describe
DEPLOYABLE_LAYOUT: dict[str, slice] = {
    "imu_specific_force": slice(0, 3),  # body, m/s^2, with the drone's noise and bias
    "imu_gyro": slice(3, 6),  # body, rad/s
    "last_action": slice(6, 10),  # the action of the previous step, [-1, 1]
    "course_progress": slice(10, 11),  # gates passed / course length (the race status)
    "time_fraction": slice(11, 12),  # elapsed / episode time limit
    "target_gate_fraction": slice(12, 13),  # active gate index / number of gates
    "camera_age": slice(13, 14),  # s since the shown frame was captured (latency included)
    "gate0_corners": slice(14, 26),  # 4 inner corners x (u, v, visible), current frame
    "gate1_corners": slice(26, 38),
    "prev_gate0_corners": slice(38, 50),  # the same in the frame before (the history)
    "prev_gate1_corners": slice(50, 62),
}
DEPLOYABLE_DIM = 62

DEPLOYABLE_DESCRIPTION: dict[str, str] = {
    "imu_specific_force": "accelerometer: specific force, body frame (m/s^2), noisy",
    "imu_gyro": "gyroscope, body frame (rad/s), noisy",
    "last_action": "the previous action [thrust, roll, pitch, yaw rate], [-1, 1]",
    "course_progress": "gate passages so far / course length",
    "time_fraction": "elapsed time / episode time limit",
    "target_gate_fraction": "index of the active gate / number of gates",
    "camera_age": "age of the shown camera frame (s)",
    **{f"{prefix}gate{k}_corners": f"{'previous' if prefix else 'current'} frame: the four "
       f"inner corners of gate {k} ahead, (u, v) normalized to [-1, 1] and a visible flag"
       for prefix in ("", "prev_") for k in range(DEPLOYABLE_GATES)},
}

#: Observation layouts by name (``[env] observation``); race39 and gate_frame share one.
LAYOUTS: dict[str, dict[str, slice]] = {"race39": OBS_LAYOUT, "gate_frame": OBS_LAYOUT,
                                        "gate_pose": GATE_POSE_LAYOUT,
                                        "deployable": DEPLOYABLE_LAYOUT}
#: The 39-D observations of the true state (what a privileged critic or a teacher reads).
STATE_OBSERVATIONS = ("race39", "gate_frame", "gate_pose")
#: Those of them that carry no absolute position or heading.
POSITION_FREE = ("gate_frame", "gate_pose")


def layout_of(observation: str) -> tuple[dict[str, slice], int]:
    """(layout table, size) of an observation name."""
    layout = LAYOUTS[observation]
    return layout, max(s.stop for s in layout.values())
