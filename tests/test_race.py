"""Gate logic, built case by case by hand: no simulator involved."""

import math

import numpy as np
import pytest

from icarus.race import (
    CRASH_ARENA,
    CRASH_GATE,
    CRASH_GROUND,
    CRASH_NONE,
    CRASH_NONFINITE,
    crash_cause,
    gate_events,
    lookahead_gates,
)
from icarus.tracks import Gate, Track, TrackBatch


def arrays(*gates: Gate, laps: int = 1, n: int = 1) -> TrackBatch:
    """The track of ``gates`` for ``n`` envs."""
    track = Track(gates=list(gates), start_position=(0, 0, 1.5), arena_min=(-20, -20, 0),
                  arena_max=(20, 20, 8), laps=laps)
    return TrackBatch.from_tracks([track] * n)


GATE = Gate(position=(5.0, 0.0, 1.5), yaw=0.0, size=1.0, frame_width=0.1)


def events(prev, new, ta=None, target=0):
    ta = ta or arrays(GATE)
    passed, hit = gate_events(np.array([prev], float), np.array([new], float), ta,
                              np.array([target]))
    return bool(passed[0]), bool(hit[0])


def test_through_the_centre_passes():
    assert events((4.9, 0, 1.5), (5.1, 0, 1.5)) == (True, False)


def test_through_the_opening_off_centre_passes():
    assert events((4.9, 0.45, 1.9), (5.1, 0.45, 1.9)) == (True, False)


@pytest.mark.parametrize("offset", [(0.55, 0.0), (0.0, -0.55), (-0.58, 0.3)])
def test_through_the_frame_band_is_a_crash(offset):
    dy, dz = offset
    assert events((4.9, dy, 1.5 + dz), (5.1, dy, 1.5 + dz)) == (False, True)


def test_beside_the_gate_is_nothing():
    assert events((4.9, 1.5, 1.5), (5.1, 1.5, 1.5)) == (False, False)
    assert events((4.9, 0.0, 3.0), (5.1, 0.0, 3.0)) == (False, False)


def test_backwards_through_the_opening_does_not_pass():
    assert events((5.1, 0, 1.5), (4.9, 0, 1.5)) == (False, False)


def test_backwards_through_the_frame_is_a_crash():
    assert events((5.1, 0.55, 1.5), (4.9, 0.55, 1.5)) == (False, True)


def test_fast_crossing_within_one_step_passes():
    # 60 m in one step: both end points are far from the gate, the segment crosses it.
    assert events((-25.0, 0, 1.5), (35.0, 0, 1.5)) == (True, False)


def test_diagonal_crossing_uses_the_crossing_point():
    # ends are 0.9 m off-axis on either side; the segment crosses the plane at y = 0
    assert events((4.0, -0.9, 1.5), (6.0, 0.9, 1.5)) == (True, False)
    # same slope, shifted: crosses the plane at y = 0.55, in the frame band
    assert events((4.0, -0.35, 1.5), (6.0, 1.45, 1.5)) == (False, True)


def test_approaching_without_crossing_is_nothing():
    assert events((4.0, 0, 1.5), (4.99, 0, 1.5)) == (False, False)


def test_only_the_target_gate_counts_as_passed():
    a = Gate(position=(5.0, 0.0, 1.5))
    b = Gate(position=(10.0, 0.0, 1.5))
    ta = arrays(a, b)
    assert events((9.9, 0, 1.5), (10.1, 0, 1.5), ta, target=0) == (False, False)
    assert events((9.9, 0, 1.5), (10.1, 0, 1.5), ta, target=1) == (True, False)


def test_rotated_gate_uses_its_normal():
    g = Gate(position=(0.0, 5.0, 1.5), yaw=math.pi / 2)  # passage along +y
    ta = arrays(g)
    assert events((0, 4.9, 1.5), (0, 5.1, 1.5), ta) == (True, False)
    assert events((-0.1, 5.2, 1.5), (0.1, 5.2, 1.5), ta) == (False, False)  # parallel to it
    assert events((0.55, 4.9, 1.5), (0.55, 5.1, 1.5), ta) == (False, True)


def test_vectorized_over_envs():
    ta = arrays(GATE, n=4)
    prev = np.array([[4.9, 0, 1.5], [4.9, 0.55, 1.5], [4.9, 2, 1.5], [5.1, 0, 1.5]])
    new = prev + np.array([0.2, 0, 0])
    new[3] = [4.9, 0, 1.5]
    passed, hit = gate_events(prev, new, ta, np.zeros(4, dtype=int))
    assert passed.tolist() == [True, False, False, False]
    assert hit.tolist() == [False, True, False, False]


def test_crash_causes():
    ta = arrays(GATE, n=5)
    pos = np.array([[0, 0, 1.5], [0, 0, 0.05], [25, 0, 1.5], [0, 0, 1.5], [0, 0, 1.5]], float)
    finite = np.array([True, True, True, True, False])
    frame = np.array([False, False, False, True, False])
    cause = crash_cause(pos, finite, frame, ta, ground_clearance=0.1)
    assert cause.tolist() == [CRASH_NONE, CRASH_GROUND, CRASH_ARENA, CRASH_GATE, CRASH_NONFINITE]


def test_lookahead_repeats_last_gate_and_wraps_laps():
    gates = [Gate(position=(5.0 * (i + 1), 0, 1.5)) for i in range(3)]
    single = arrays(*gates, n=4)
    assert lookahead_gates(np.array([0, 1, 2, 3]), single.course_length, single.num_gates,
                           3).tolist() == [[0, 1, 2], [1, 2, 2], [2, 2, 2], [2, 2, 2]]
    lapped = arrays(*gates, laps=2, n=3)
    assert lookahead_gates(np.array([1, 2, 5]), lapped.course_length, lapped.num_gates,
                           3).tolist() == [[1, 2, 0], [2, 0, 1], [2, 2, 2]]
