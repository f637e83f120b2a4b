"""Tracks: built-ins, generators, TOML files and their validation messages."""

import math

import numpy as np
import pytest

from icarus.errors import IcarusUserError
from icarus.tracks import TrackBatch, get_track, load_track_file

GOOD = """
name = "mine"
start_position = [0.0, 0.0, 1.5]
arena_min = [-5.0, -5.0, 0.0]
arena_max = [20.0, 5.0, 5.0]

[[gates]]
position = [5.0, 0.0, 1.5]

[[gates]]
position = [10.0, 1.0, 2.0]
yaw = 0.2
size = 1.2
"""


@pytest.mark.parametrize("name", ["straight-3", "straight-10", "slalom-5", "circle-8",
                                  "circle-3", "random-6", "random-10-seed4", "split-s", "hover"])
def test_builtin_tracks_are_valid(name):
    track = get_track(name)
    assert track.num_gates >= 1
    ta = TrackBatch.from_tracks([track])
    assert np.allclose(np.linalg.norm(ta.normals[0], axis=1), 1.0)


def test_generated_families_take_the_gate_count():
    assert get_track("straight-7").num_gates == 7
    assert get_track("circle-12").num_gates == 12


def test_circle_gates_face_along_the_circle():
    track = get_track("circle-8")
    for g in track.gates:
        radial = np.array(g.position[:2]) / np.linalg.norm(g.position[:2])
        normal = np.array([math.cos(g.yaw), math.sin(g.yaw)])
        assert abs(radial @ normal) < 1e-9  # tangent


def test_split_s_stacks_two_gates():
    gates = get_track("split-s").gates
    assert len(gates) == 7
    assert gates[3].position[:2] == gates[4].position[:2]
    assert (gates[3].position[2], gates[4].position[2]) == (3.4, 1.42)


def test_random_tracks_are_seeded():
    a, b, c = (get_track(n) for n in ("random-6-seed3", "random-6-seed3", "random-6-seed4"))
    assert a == b
    assert a.gates != c.gates
    assert get_track("random-6") == get_track("random-6-seed0")


def test_toml_round_trip(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD)
    track = load_track_file(path)
    assert track.name == "mine" and track.gates[1].size == 1.2
    again = tmp_path / "again.toml"
    again.write_text(track.to_toml())
    assert load_track_file(again) == track
    assert get_track(str(path)) == track


@pytest.mark.parametrize(
    "edit, field, fix",
    [
        (("position = [5.0, 0.0, 1.5]", "position = [5.0, nan, 1.5]"), "gates.0.position",
         "finite"),
        (("position = [5.0, 0.0, 1.5]", "position = [5.0, 0.0, 0.3]"), "gates[0].position",
         "raise z"),
        (("position = [10.0, 1.0, 2.0]", "position = [30.0, 1.0, 2.0]"), "gates[1].position",
         "enlarge the arena"),
        (("position = [10.0, 1.0, 2.0]", "position = [5.5, 0.0, 1.5]"), "overlap",
         "move one of them"),
        (("size = 1.2", "sise = 1.2"), "gates.1.sise", "unknown key"),
        (("name = ", "nmae = "), "nmae", "unknown key"),
        (("yaw = 0.2", "yaw = inf"), "gates.1.yaw", "finite"),
        (("size = 1.2", "size = -1.0"), "gates.1.size", "greater than 0"),
        (("size = 1.2", 'size = "big"'), "gates.1.size", "valid number"),
    ],
)
def test_invalid_tracks_name_file_field_and_fix(tmp_path, edit, field, fix):
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(*edit))
    with pytest.raises(IcarusUserError) as err:
        load_track_file(path)
    message = str(err.value)
    assert str(path) in message and field in message and fix in message


def test_track_without_gates(tmp_path):
    path = tmp_path / "empty-gates.toml"
    path.write_text('name = "x"\ngates = []\n')
    with pytest.raises(IcarusUserError, match="at least one gate"):
        load_track_file(path)


@pytest.mark.parametrize("content, message", [("", "empty"), ("gates = [", "not valid TOML")])
def test_empty_and_broken_files(tmp_path, content, message):
    path = tmp_path / "t.toml"
    path.write_text(content)
    with pytest.raises(IcarusUserError, match=message):
        load_track_file(path)


def test_unknown_track_names_suggest_a_close_one():
    with pytest.raises(IcarusUserError, match="did you mean 'circle-8'"):
        get_track("cirle-8")
    with pytest.raises(IcarusUserError, match="does not exist"):
        get_track("nowhere/track.toml")
    with pytest.raises(IcarusUserError, match="gate count must be"):
        get_track("straight-0")


AWKWARD = ['Bob\'s "track"', "back\\slash [x] = {y}", "tab\tand\nnewline", "ünïcødé ✈", ""]


def _every_builtin_and_generated_track() -> list[str]:
    from icarus.tracks.names import _FAMILIES, _FIXED

    names = [f"{family}-{n}" for family in _FAMILIES for n in (3, 7)]
    return names + list(_FIXED) + [f"random-{n}-seed{s}" for n, s in ((4, 1), (9, 12))]


@pytest.mark.parametrize("name", _every_builtin_and_generated_track())
def test_every_track_round_trips_through_toml_with_awkward_strings(name, tmp_path):
    import tomllib

    base = get_track(name)
    for text in AWKWARD:
        track = base.model_copy(update={"name": text or "x", "description": text})
        written = track.to_toml()
        tomllib.loads(written)  # valid TOML
        path = tmp_path / "t.toml"
        path.write_text(written, encoding="utf-8")
        assert load_track_file(path) == track


def test_run_config_round_trips_with_awkward_strings(tmp_path):
    from icarus.config import RunConfig, load_run_config
    from icarus.drone import RACER

    for text in AWKWARD[:4]:
        drone = RACER.model_copy(update={"name": text, "source": text})
        config = RunConfig.model_validate({"env": {"drone": drone.to_dict()},
                                           "train": {"track": f"tracks/{text}.toml"}})
        path = tmp_path / "run.toml"
        path.write_text(config.to_toml(), encoding="utf-8")
        assert load_run_config(path) == config
