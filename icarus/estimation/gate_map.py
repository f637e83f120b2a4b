"""The gate map: each gate's four inner corners in the world, and which gates a frame
shows.

A gate's corners are ``centre + half (s_lat lateral + s_up up)`` with ``(s_lat, s_up)``
in ``CORNER_SIGNS`` order (upper left, upper right, lower right, lower left as the drone
sees the gate from its front), the order of the deployable observation's corner slots.
The race status's active gate index tells which gates a frame's slots hold: slot 0 the
active (target) gate, slot 1 the one after (``icarus.race.lookahead_gates``).
"""

from __future__ import annotations

import numpy as np

from ..race import lookahead_gates

CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


def gate_corners(track, rows: np.ndarray, gates: np.ndarray) -> np.ndarray:
    """(n, G, 4, 3) world corners of gates ``gates`` (n, G) of the tracks of env ``rows``
    in a ``TrackBatch``."""
    rr = rows[:, None]
    centers, lat, up = track.centers[rr, gates], track.laterals[rr, gates], track.ups[rr, gates]
    half = track.half_size[rr, gates][..., None, None]
    s = CORNER_SIGNS
    return centers[:, :, None] + half * (s[None, None, :, :1] * lat[:, :, None]
                                         + s[None, None, :, 1:] * up[:, :, None])


def seen_gates(track, rows: np.ndarray, course_index: np.ndarray, count: int) -> np.ndarray:
    """(n, count) the gate index of each frame slot, from the race status (gate passages
    so far, the active gate index)."""
    return lookahead_gates(course_index, track.course_length[rows], track.num_gates[rows],
                           count)


def start_pose_guess(track, rows: np.ndarray, course_index: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(position (n, 3), yaw (n,)): where the env's rules start a drone that has passed
    ``course_index`` gates: the track's start pose, or 0.5 m past the last gate passed
    along its normal (``DroneRacingEnv._start_states``), before the start noise."""
    position = track.start_position[rows].copy()
    yaw = track.start_yaw[rows].copy()
    passed = course_index > 0
    if passed.any():
        r = rows[passed]
        last = (course_index[passed] - 1) % track.num_gates[r]
        normal = track.normals[r, last]
        position[passed] = track.centers[r, last] + 0.5 * normal
        yaw[passed] = np.arctan2(normal[:, 1], normal[:, 0])
    return position, yaw
