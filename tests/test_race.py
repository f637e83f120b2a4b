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
    frame_contacts,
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


def events(prev, new, ta=None, target=0, radius=0.0, depth=0.0):
    ta = ta or arrays(GATE)
    passed, hit = gate_events(np.array([prev], float), np.array([new], float), ta,
                              np.array([target]), radius=radius, depth=depth)
    return bool(passed[0]), bool(hit[0])


# the competition's drone and gate: 0.15 m collision radius, 0.26 m deep frame
BODY = {"radius": 0.15, "depth": 0.26}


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


def test_a_chassis_in_the_frame_is_a_crash_though_the_centre_is_inside():
    # the centre crosses 0.45 m off-axis, inside the 0.5 m half opening; the 0.15 m body
    # reaches 0.6 m, into the frame: a point passes, the drone hits
    assert events((4.9, 0.45, 1.5), (5.1, 0.45, 1.5)) == (True, False)
    assert events((4.9, 0.45, 1.5), (5.1, 0.45, 1.5), **BODY) == (False, True)
    assert events((4.9, 0.0, 1.9), (5.1, 0.0, 1.9), **BODY) == (False, True)  # the top bar


def test_a_clean_pass_with_body_and_depth_still_passes():
    assert events((4.9, 0, 1.5), (5.1, 0, 1.5), **BODY) == (True, False)
    # 0.34 m off-axis: the body's edge at 0.49 m, clear of the 0.5 m opening
    assert events((4.9, 0.34, 1.84), (5.1, 0.34, 1.84), **BODY) == (True, False)
    assert events((4.0, 0.0, 1.5), (6.0, 0.0, 1.5), **BODY) == (True, False)  # end to end


def test_a_fast_crossing_with_body_and_depth_still_passes():
    assert events((-25.0, 0, 1.5), (35.0, 0, 1.5), **BODY) == (True, False)


@pytest.mark.parametrize("x", [4.9, 5.04, 5.12])  # inside the 0.26 m depth, either side
def test_a_side_on_strike_of_the_frames_depth_is_a_crash(x):
    # sideways into the frame without crossing the gate's plane
    assert events((x, 1.2, 1.5), (x, 0.52, 1.5), depth=0.26) == (False, True)
    assert events((x, 1.2, 1.5), (x, 0.52, 1.5)) == (False, False)  # a flat gate: nothing
    assert events((x, 0.0, 2.5), (x, 0.0, 1.95), **BODY) == (False, True)  # onto the top


def test_beside_the_depth_is_nothing():
    # the same sideways move in front of the frame, clear of depth/2 + radius
    assert events((4.7, 1.2, 1.5), (4.7, 0.52, 1.5), **BODY) == (False, False)
    assert events((5.3, 1.2, 1.5), (5.3, 0.52, 1.5), **BODY) == (False, False)
    # the body's reach counts in front: 0.13 + 0.15 = 0.28 m from the plane
    assert events((4.75, 1.2, 1.5), (4.75, 0.52, 1.5), **BODY) == (False, True)
    # and beside the frame's outer edge: 0.6 + 0.15
    assert events((4.9, 0.7, 1.5), (5.1, 0.7, 1.5), **BODY) == (False, True)
    assert events((4.9, 0.8, 1.5), (5.1, 0.8, 1.5), **BODY) == (False, False)


def test_a_diagonal_entry_that_clips_the_inner_wall_in_the_depth_is_a_crash():
    # at 45 degrees, crossing the mid plane 0.4 m off-axis (inside the 0.5 m half opening):
    # through a flat gate a pass; 0.13 m further along, still inside a 0.26 m deep frame,
    # the centre is at 0.53 m, in the wall
    assert events((4.6, 0.0, 1.5), (5.4, 0.8, 1.5)) == (True, False)
    assert events((4.6, 0.0, 1.5), (5.4, 0.8, 1.5), depth=0.26) == (False, True)
    # the same entry 0.2 m off-axis clears the wall by 0.17 m
    assert events((4.8, 0.0, 1.5), (5.2, 0.4, 1.5), depth=0.26) == (True, False)


def test_body_and_depth_on_a_leaning_gate_use_its_axes():
    g = Gate(position=(0.0, 0.0, 3.0), roll=0.5, pitch=-0.3, size=1.0, frame_width=0.1)
    ta = arrays(g)
    n, lat, up = np.asarray(g.axes)  # rows: normal, lateral, up
    c = np.asarray(g.position)
    assert events(c - 0.2 * n, c + 0.2 * n, ta, **BODY) == (True, False)
    off = c + 0.45 * lat
    assert events(off - 0.2 * n, off + 0.2 * n, ta, **BODY) == (False, True)
    side = c + 0.1 * n
    assert events(side + 1.2 * up, side + 0.52 * up, ta, **BODY) == (False, True)


def test_body_and_depth_vectorized_over_envs_and_padding():
    # env 1 flies a two-gate track, env 0 a one-gate track padded to two gates
    one = Track(gates=[GATE], start_position=(0, 0, 1.5))
    two = Track(gates=[GATE, Gate(position=(9.0, 0.0, 1.5))], start_position=(0, 0, 1.5))
    ta = TrackBatch.from_tracks([one, two, two])
    prev = np.array([[4.9, 0, 1.5], [8.9, 0.45, 1.5], [5.0, 1.2, 1.5]])
    new = prev + np.array([[0.2, 0, 0], [0.2, 0, 0], [0, -0.68, 0]])
    passed, hit = gate_events(prev, new, ta, np.array([0, 1, 0]), **BODY)
    assert passed.tolist() == [True, False, False]
    assert hit.tolist() == [False, True, True]
    # the padded slot of env 0 (zero normal, zero size) never touches the drone
    assert not frame_contacts(prev, new, ta, **BODY)[0, 1]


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


@pytest.mark.parametrize("depth", [0.0, 0.26])
def test_the_env_flies_its_drones_radius_through_its_gate_depth(monkeypatch, depth):
    import icarus
    import icarus.env as env_module

    seen = []

    def spy(*args, **kwargs):
        seen.append(kwargs)
        return gate_events(*args, **kwargs)

    monkeypatch.setattr(env_module, "gate_events", spy)
    env = icarus.make_env("mujoco", "straight-3", num_envs=2, seed=0, drone="crazyflie",
                          gate_depth=depth)
    env.reset(seed=0)
    env.step(np.zeros((2, 4), dtype=np.float32))
    env.close()
    assert seen == [{"radius": 0.06, "depth": depth}]
