"""A track per env: batched race logic against the single-track logic, leaning gates,
per-env tracks in the env, and the gate-frame observation's invariance."""

import math

import numpy as np
import pytest

import icarus
from icarus.drone import RACER
from icarus.errors import IcarusUserError
from icarus.observation import GATE_POSE_LAYOUT, OBS_LAYOUT
from icarus.race import gate_events, lookahead_gates, plane_crossings
from icarus.state import quat_to_rotmat
from icarus.tracks import Gate, Track, TrackBatch, get_track, load_track_file
from icarus.tracks.generator import generate
from icarus.tracks.source import GeneratedTracks, TrackList
from policies.scripted import ScriptedPilot

TRACKS = ["straight-3", "slalom-5", "circle-8", "split-s", "gen-seed3", "gen-seed11"]


def test_batched_race_logic_equals_each_track_alone():
    """Rows of different tracks (3..20 gates, padded) give, row by row, what each track gives
    in a batch of its own, for random segments near the gates."""
    tracks = [get_track(name) for name in TRACKS]
    rng = np.random.default_rng(0)
    rows = rng.integers(0, len(tracks), size=600)
    batch = TrackBatch.from_tracks([tracks[i] for i in rows])
    assert batch.max_gates == max(t.num_gates for t in tracks)
    target = np.array([rng.integers(tracks[i].num_gates) for i in rows])
    centers = np.array([tracks[i].gates[g].position for i, g in zip(rows, target, strict=True)])
    prev = centers + rng.normal(0, 0.8, (rows.size, 3))
    new = centers + rng.normal(0, 0.8, (rows.size, 3))
    passed, hit = gate_events(prev, new, batch, target)
    fwd, bwd, radial = plane_crossings(prev, new, batch)
    for k, i in enumerate(rows):
        alone = TrackBatch.from_tracks([tracks[i]])
        p1, h1 = gate_events(prev[k:k + 1], new[k:k + 1], alone, target[k:k + 1])
        assert (passed[k], hit[k]) == (p1[0], h1[0])
        f1, b1, r1 = plane_crossings(prev[k:k + 1], new[k:k + 1], alone)
        g = tracks[i].num_gates
        assert (fwd[k, :g] == f1[0]).all() and (bwd[k, :g] == b1[0]).all()
        assert np.array_equal(radial[k, :g], r1[0])
        assert not fwd[k, g:].any() and not bwd[k, g:].any()  # padding never crosses
    assert passed.sum() > 20 and hit.sum() > 20  # the sample exercised both


def test_lookahead_per_env_course_lengths():
    batch = TrackBatch.from_tracks([get_track("straight-3"), get_track("straight-5")])
    ahead = lookahead_gates(np.array([2, 2]), batch.course_length, batch.num_gates, 3)
    assert ahead.tolist() == [[2, 2, 2], [2, 3, 4]]


def leaning_track(roll=0.0, pitch=0.0):
    gate = Gate(position=(5.0, 0.0, 3.0), roll=roll, pitch=pitch, size=1.0, frame_width=0.2)
    return TrackBatch.from_tracks([Track(gates=[gate], start_position=(0, 0, 3),
                                         arena_min=(-10, -10, 0), arena_max=(10, 10, 8))])


def through(batch, y, z, normal=(1.0, 0.0, 0.0)):
    n = np.asarray(normal)
    c = np.array([5.0, y, z])
    passed, hit = gate_events((c - 0.1 * n)[None], (c + 0.1 * n)[None], batch,
                              np.zeros(1, dtype=int))
    return bool(passed[0]), bool(hit[0])


def test_a_rolled_gate_is_a_rotated_square():
    """Rolled 30 deg: a point near the corner of the turned opening passes and is frame for
    the upright gate; a point near the upright opening's corner is frame for the rolled."""
    rolled, upright = leaning_track(roll=math.radians(30)), leaning_track()
    # 0.45 m along the rolled gate's lateral axis and 0.45 m along its up axis
    lat = np.array([0.0, math.cos(math.radians(30)), math.sin(math.radians(30))])
    up = np.array([0.0, -math.sin(math.radians(30)), math.cos(math.radians(30))])
    p = 0.45 * lat + 0.45 * up
    assert through(rolled, p[1], 3.0 + p[2]) == (True, False)
    assert through(upright, p[1], 3.0 + p[2]) == (False, True)  # 0.62 m up: frame
    assert through(upright, 0.45, 3.45) == (True, False)
    assert through(rolled, 0.45, 3.45) == (False, True)


def test_a_pitched_gate_passes_along_its_tilted_normal():
    pitched = leaning_track(pitch=math.radians(-30))  # normal points 30 deg up
    normal = np.array([math.cos(math.radians(30)), 0.0, math.sin(math.radians(30))])
    assert through(pitched, 0.0, 3.0, normal) == (True, False)
    # along the tilted up axis: 0.45 m is inside the opening, 0.58 m is on the frame
    up = np.array([-math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))])
    for reach, expected in ((0.45, (True, False)), (0.58, (False, True))):
        c = np.array([5.0, 0.0, 3.0]) + reach * up
        passed, hit = gate_events((c - 0.1 * normal)[None], (c + 0.1 * normal)[None],
                                  pitched, np.zeros(1, dtype=int))
        assert (bool(passed[0]), bool(hit[0])) == expected
    # a level flight through the centre still crosses the tilted plane inside the opening
    assert through(pitched, 0.0, 3.0) == (True, False)


def test_leans_beyond_30_degrees_are_refused_with_the_limit(tmp_path):
    path = tmp_path / "lean.toml"
    path.write_text(Track(gates=[Gate(position=(5, 0, 3))], start_position=(0, 0, 3))
                    .to_toml().replace("roll = 0.0", "roll = 0.7"))
    with pytest.raises(IcarusUserError, match=r"roll.*0\.5235"):
        load_track_file(path)


def test_leaning_gates_round_trip_through_toml(tmp_path):
    track = generate(seed=4)[0]
    assert any(g.roll != 0 or g.pitch != 0 for g in track.gates)
    path = tmp_path / "t.toml"
    path.write_text(track.to_toml())
    assert load_track_file(path) == track


def test_ground_check_uses_the_lowest_corner_of_a_leaning_gate():
    with pytest.raises(ValueError, match="lowest corner"):
        # upright its frame bottom is at 0.05 m; rolled 30 deg a corner goes below 0
        Track(gates=[Gate(position=(5, 0, 0.65), roll=math.radians(30), frame_width=0.1)],
              start_position=(0, 0, 1))
    Track(gates=[Gate(position=(5, 0, 0.65), frame_width=0.1)], start_position=(0, 0, 1))


def fly(env, steps=2000):
    """Scripted pilot until each env's first episode ends: (gates, success, crash) per env."""
    pilot = ScriptedPilot(env.drone)
    obs, _ = env.reset(seed=0)
    n = env.num_envs
    out: list = [None] * n
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(pilot(obs))
        for i in np.flatnonzero(term | trunc):
            if out[i] is None:
                out[i] = (int(info["gates_passed"][i]), bool(info["success"][i]),
                          str(info["crash_cause"][i]))
        if all(o is not None for o in out):
            break
    return out


def test_a_track_per_env_flies_like_each_track_alone():
    names = ["straight-3", "slalom-5", "circle-4", "split-s"]
    # the scripted pilot grazes the frames' edges: a drone of 1 mm collision radius through
    # flat gates (nearly the point of the first race logic) flies every course, so the
    # comparison covers whole courses
    thin = {**RACER.to_dict(), "collision_radius": 0.001}
    quiet = dict(start_position_noise=0.0, start_yaw_noise=0.0, episode_time=15.0,
                 drone=thin, gate_depth=0.0)
    mixed = fly(icarus.make_env("mujoco", names, num_envs=4, seed=0, **quiet))
    alone = [fly(icarus.make_env("mujoco", name, num_envs=1, seed=0, **quiet))[0]
             for name in names]
    assert mixed == alone
    assert [m[0] for m in mixed] == [3, 5, 4, 7]


def test_a_finished_episode_draws_a_new_track_for_that_env_alone():
    tracks = [get_track(f"straight-{n}") for n in (3, 4, 5, 6)]
    env = icarus.make_env("mujoco", TrackList(tracks), num_envs=3, seed=1, episode_time=0.2)
    env.reset(seed=1)
    assert [t.name for t in env.env_tracks] == ["straight-3", "straight-4", "straight-5"]
    hover = np.tile([env.drone.hover_action, 0, 0, 0], (3, 1)).astype(np.float32)
    seen = set()
    for _ in range(200):
        before = list(env.env_tracks)
        _, _, term, trunc, info = env.step(hover)
        done = term | trunc
        assert "track_id" in info and info["track_id"].shape == (3,)
        for i in range(3):
            if not done[i]:
                assert env.env_tracks[i] is before[i]
        seen.update(t.name for t in env.env_tracks)
    assert len(seen) == 4  # later episodes draw from the whole list
    with pytest.raises(RuntimeError, match="track per env"):
        _ = env.track


def test_generated_source_is_reproducible_and_reports_seeds():
    def draws(seed):
        env = icarus.make_env("mujoco", GeneratedTracks(seeds=(0, 50)), num_envs=4, seed=seed)
        env.reset(seed=seed)
        return [t.name for t in env.env_tracks]

    assert draws(3) == draws(3)
    assert draws(3) != draws(4)
    assert all(name.startswith("gen-seed") for name in draws(3))


def test_hover_and_race_tracks_do_not_share_an_env():
    with pytest.raises(IcarusUserError, match="hover and race"):
        icarus.make_env("mujoco", ["hover", "straight-3"], num_envs=2)


@pytest.mark.parametrize("observation", ["gate_frame", "gate_pose"])
def test_gate_frame_observation_is_the_same_for_a_moved_and_turned_world(observation):
    """The same flight over a track and over that track moved 20 m and turned 90 degrees:
    the position-free observations agree to float precision at every step; race39 does
    not."""
    track = generate(seed=5)[0]
    moved = track.transformed((20.0, -15.0, 0.0), math.pi / 2)

    def flight(t, observation):
        env = icarus.make_env("mujoco", t, num_envs=1, seed=0, observation=observation,
                              start_position_noise=0.0, start_yaw_noise=0.0, episode_time=30)
        pilot = ScriptedPilot(env.drone)
        obs, _ = env.reset(seed=0)
        out, passed = [obs.copy()], 0
        for _ in range(400):
            obs, _, term, trunc, info = env.step(pilot(obs))
            passed += int(info["passed_gate"][0])
            out.append(info["final_obs"] if (term | trunc)[0] else obs.copy())
            if (term | trunc)[0]:
                break
        return np.concatenate(out), passed

    a, passed = flight(track, observation)
    b, _ = flight(moved, observation)
    assert passed >= 2  # the flight crossed gates, so the frame moved from gate to gate
    assert a.shape == b.shape and np.abs(a - b).max() < 1e-4
    world_a, _ = flight(track, "race39")
    world_b, _ = flight(moved, "race39")
    position = OBS_LAYOUT["position"]
    assert np.abs(world_a[:, position] - world_b[:, position]).max() > 10


def test_gate_frame_slots_read_relative_to_the_last_gate():
    track = get_track("straight-3").transformed((30.0, 40.0, 0.0), math.pi / 2)
    env = icarus.make_env("mujoco", track, num_envs=1, seed=0, observation="gate_frame",
                          start_position_noise=0.0, start_yaw_noise=0.0)
    obs, _ = env.reset(seed=0)
    L = OBS_LAYOUT
    # at the start pose: origin and heading are the start's; z is the altitude
    assert np.allclose(obs[0, L["position"]], [0.0, 0.0, 1.5], atol=1e-6)
    assert abs(obs[0, L["rpy"]][2]) < 1e-6
    assert np.allclose(obs[0, L["gate0_rel_position"]], [5.0, 0.0, 0.0], atol=1e-5)


def test_gate_pose_carries_the_gates_passage_directions_and_openings():
    """Along a scripted flight over a generated track with pitched gates of several sizes,
    ``gate_pose`` holds the target and next gates' normals in the body frame, scaled to
    their openings, and every other slot is the gate-frame observation's (the body-frame
    velocity included)."""
    track = generate(seed=5)[0]
    assert len({g.size for g in track.gates}) > 1
    assert any(abs(g.normal[2]) > 0.05 for g in track.gates)  # a pitched gate
    kw = dict(num_envs=1, seed=0, start_position_noise=0.0, start_yaw_noise=0.0,
              episode_time=30)
    pose = icarus.make_env("mujoco", track, observation="gate_pose", **kw)
    frame = icarus.make_env("mujoco", track, observation="gate_frame", **kw)
    pilot = ScriptedPilot(pose.drone)
    obs, _ = pose.reset(seed=0)
    ref, _ = frame.reset(seed=0)
    L, ta = GATE_POSE_LAYOUT, pose.track_batch
    axes = np.array([g.normal * g.size for g in track.gates])
    same = np.ones(39, dtype=bool)
    for name in ("gate0_passage", "gate1_passage"):
        same[L[name]] = False
    assert same[L["gate0_rel_velocity"]].all()
    passed, targets = 0, set()
    for _ in range(400):
        ahead = lookahead_gates(pose.race.course_index, ta.course_length, ta.num_gates, 3)[0]
        targets.add(int(ahead[0]))
        rot = quat_to_rotmat(pose._state.quaternion)[0]
        np.testing.assert_allclose(obs[0, L["gate0_passage"]], rot.T @ axes[ahead[0]],
                                   atol=1e-5)
        np.testing.assert_allclose(obs[0, L["gate1_passage"]], rot.T @ axes[ahead[1]],
                                   atol=1e-5)
        np.testing.assert_allclose(obs[0, same], ref[0, same], atol=1e-5)
        action = pilot(obs)
        obs, _, term, trunc, info = pose.step(action)
        ref = frame.step(action)[0]
        passed += int(info["passed_gate"][0])
        if (term | trunc)[0]:
            break
    assert passed >= 2 and len(targets) >= 3


def test_gate_pose_layout_covers_39_slots_once_and_describes_each():
    from icarus.observation import GATE_POSE_DESCRIPTION

    covered = np.zeros(39, dtype=int)
    for part in GATE_POSE_LAYOUT.values():
        covered[part] += 1
    assert (covered == 1).all()
    assert set(GATE_POSE_DESCRIPTION) == set(GATE_POSE_LAYOUT)
