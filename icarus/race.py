"""Race logic as pure, vectorized functions of positions: gate passage, crashes.

These functions take arrays and return arrays; nothing here touches a
simulator, so every case is testable by building positions by hand.

Gate passage is geometry: the segment between two successive drone
positions must cross the gate's plane along its normal, and the crossing
point must lie inside the opening. A crossing through the frame band (in
either direction) is a collision. The drone is treated as a point at its
centre of mass; a drone that crosses within one step still passes, however
fast, because the test uses the segment and not the end points.

Tracks come batched (``TrackBatch``): env i flies row i, so every env may
fly a track of its own; padded gate slots never cross and are masked.
"""

from __future__ import annotations

import numpy as np

from .tracks.batch import TrackBatch  # the module, not the package: no import circle

# Crash causes, as integer codes in arrays and as names in ``info``.
CRASH_NONE, CRASH_GROUND, CRASH_GATE, CRASH_ARENA, CRASH_NONFINITE = range(5)
CRASH_CAUSES = ("none", "ground", "gate_frame", "out_of_arena", "non_finite_state")


def plane_crossings(
    prev_pos: np.ndarray, pos: np.ndarray, track: TrackBatch
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crossings of every gate plane by the segments prev_pos -> pos.

    Returns ``forward`` (N, G) (crossed along the normal), ``backward`` (N, G)
    and ``radial`` (N, G): the crossing point's distance from the gate centre
    in the gate plane, measured as max(|lateral|, |up|) along the gate's own axes (square
    opening, upright or leaning),
    ``inf`` where there is no crossing.
    """
    rel_prev = prev_pos[:, None, :] - track.centers  # (N, G, 3)
    rel_new = pos[:, None, :] - track.centers
    d_prev = np.einsum("ngk,ngk->ng", rel_prev, track.normals)
    d_new = np.einsum("ngk,ngk->ng", rel_new, track.normals)
    forward = (d_prev < 0.0) & (d_new >= 0.0) & track.valid
    backward = (d_prev >= 0.0) & (d_new < 0.0) & track.valid
    crossing = forward | backward
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crossing, d_prev / (d_prev - d_new), 0.0)
    point = rel_prev + t[..., None] * (rel_new - rel_prev)  # relative to the gate centre
    lateral = np.abs(np.einsum("ngk,ngk->ng", point, track.laterals))
    vertical = np.abs(np.einsum("ngk,ngk->ng", point, track.ups))
    radial = np.where(crossing, np.maximum(lateral, vertical), np.inf)
    return forward, backward, radial


def gate_events(
    prev_pos: np.ndarray, pos: np.ndarray, track: TrackBatch, target_gate: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(passed, frame_hit), both (N,) bool.

    ``passed``: the target gate (index into the track's gates) was crossed
    along its normal inside the opening. ``frame_hit``: any gate's frame band
    was crossed, in either direction. Passing beside a gate, or backwards
    through its opening, is neither.
    """
    forward, backward, radial = plane_crossings(prev_pos, pos, track)
    inside = radial < track.half_size
    in_frame = ~inside & (radial < track.half_size + track.frame_width)
    rows = np.arange(pos.shape[0])
    passed = forward[rows, target_gate] & inside[rows, target_gate]
    frame_hit = ((forward | backward) & in_frame).any(axis=1)
    return passed, frame_hit


def crash_cause(
    pos: np.ndarray,
    finite: np.ndarray,
    frame_hit: np.ndarray,
    track: TrackBatch,
    ground_clearance: float,
) -> np.ndarray:
    """(N,) crash code: non-finite state, then gate frame, ground, arena bounds."""
    cause = np.full(pos.shape[0], CRASH_NONE, dtype=np.int64)
    out = ((pos < track.arena_min) | (pos > track.arena_max)).any(axis=1)
    cause[out] = CRASH_ARENA
    cause[pos[:, 2] < ground_clearance] = CRASH_GROUND
    cause[frame_hit] = CRASH_GATE
    cause[~finite] = CRASH_NONFINITE
    return cause


def lookahead_gates(course_index: np.ndarray, course_length: np.ndarray,
                    num_gates: np.ndarray, count: int) -> np.ndarray:
    """(N, count) gate indices of the next ``count`` gates of each env's course.

    ``course_index`` counts gate passages (0 .. course_length); ``course_length`` and
    ``num_gates`` are per env. Past the end of the course the slots repeat the final gate;
    on lapped tracks the indices wrap through the gate list lap after lap.
    """
    ahead = course_index[:, None] + np.arange(count)[None]
    ahead = np.minimum(ahead, course_length[:, None] - 1)
    return ahead % num_gates[:, None]
