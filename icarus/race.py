"""Race logic as pure, vectorized functions of positions: gate passage, crashes.

These functions take arrays and return arrays; nothing here touches a
simulator, so every case is testable by building positions by hand.

Gate passage is geometry: the segment between two successive drone
positions must cross the gate's mid plane along its normal, and the
crossing point must lie inside the opening by the drone's collision radius
(``radius``). The frame is a solid square ring, ``frame_width`` wide around
the opening and ``depth`` deep along the normal (centred on the gate's
plane); the drone collides with it when the segment, widened by the radius,
meets that solid anywhere, in either direction and from any side: a chassis
in the frame while its centre is inside the opening, and a side-on strike
into the frame's depth without crossing the plane, are crashes. A drone that
crosses within one step still passes, however fast, because the test uses
the segment and not the end points.

For the frame the drone is a cube of half-side ``radius`` aligned with the
gate, which holds the sphere of that radius: through the opening (flat inner
walls) the test is exact for the sphere, at the frame's outer and front edges
it is conservative by at most (sqrt(3) - 1) * radius. ``radius = 0`` and
``depth = 0`` give a point through a flat gate (the generator's racing-line
check).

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


def frame_contacts(
    prev_pos: np.ndarray, pos: np.ndarray, track: TrackBatch, radius: float = 0.0,
    depth: float = 0.0,
) -> np.ndarray:
    """(N, G) bool: the segment prev_pos -> pos, widened by ``radius``, meets a gate's frame.

    The frame of gate g is the solid {|d| <= depth/2, h <= c <= h + w} in the gate's axes
    (d along the normal, c = max(|lateral|, |up|), h the opening's half size, w the frame
    width); widened by the drone's cube it is {|d| <= depth/2 + radius,
    h - radius <= c < h + w + radius}. The segment is clipped to that slab along d, and c,
    a convex function along a line, takes every value between its least and its greatest
    on the clipped piece: the piece meets the band when they straddle it. The least lies
    at an end of the piece or where lateral or up is zero or |lateral| = |up|.
    """
    rel_prev = prev_pos[:, None, :] - track.centers  # (N, G, 3)
    step = (pos - prev_pos)[:, None, :]
    d0 = np.einsum("ngk,ngk->ng", rel_prev, track.normals)
    d1 = np.einsum("ngk,ngk->ng", step, track.normals)
    u0 = np.einsum("ngk,ngk->ng", rel_prev, track.laterals)
    u1 = np.einsum("ngk,ngk->ng", step, track.laterals)
    v0 = np.einsum("ngk,ngk->ng", rel_prev, track.ups)
    v1 = np.einsum("ngk,ngk->ng", step, track.ups)
    half_depth = depth / 2 + radius
    with np.errstate(divide="ignore", invalid="ignore"):
        # the piece of t in [0, 1] with |d0 + t d1| <= half_depth
        moving = d1 != 0.0
        ta = np.where(moving, (-half_depth - d0) / d1, -np.inf)
        tb = np.where(moving, (half_depth - d0) / d1, np.inf)
        lo = np.maximum(np.minimum(ta, tb), 0.0)
        hi = np.minimum(np.maximum(ta, tb), 1.0)
        in_slab = np.where(moving, lo <= hi, np.abs(d0) <= half_depth)
        lo = np.where(in_slab, lo, 0.0)
        hi = np.where(in_slab, hi, 0.0)

        def cheb(t: np.ndarray) -> np.ndarray:
            return np.maximum(np.abs(u0 + t * u1), np.abs(v0 + t * v1))

        ends = (cheb(lo), cheb(hi))
        least = np.minimum(*ends)
        for num, den in ((-u0, u1), (-v0, v1), (v0 - u0, u1 - v1), (-(u0 + v0), u1 + v1)):
            t = np.where(den != 0.0, num / den, lo)
            least = np.minimum(least, cheb(np.clip(np.nan_to_num(t, nan=0.0), lo, hi)))
    greatest = np.maximum(*ends)
    band_in = track.half_size - radius
    band_out = track.half_size + track.frame_width + radius
    return in_slab & (greatest >= band_in) & (least < band_out) & track.valid


def gate_events(
    prev_pos: np.ndarray, pos: np.ndarray, track: TrackBatch, target_gate: np.ndarray,
    radius: float = 0.0, depth: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(passed, frame_hit), both (N,) bool, for a drone of collision ``radius`` (m) through
    gates ``depth`` (m) deep.

    ``passed``: the target gate (index into the track's gates) was crossed along its
    normal with the centre inside the opening by ``radius``, clear of its frame.
    ``frame_hit``: the drone met any gate's frame (``frame_contacts``), in either
    direction, from the front or the side. Passing beside a gate, or backwards through
    its opening, is neither.
    """
    forward, _, radial = plane_crossings(prev_pos, pos, track)
    contact = frame_contacts(prev_pos, pos, track, radius, depth)
    rows = np.arange(pos.shape[0])
    passed = (forward[rows, target_gate]
              & (radial[rows, target_gate] < track.half_size[rows, target_gate] - radius)
              & ~contact[rows, target_gate])
    return passed, contact.any(axis=1)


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
