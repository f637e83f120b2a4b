"""The shipped generalist flies a course the same wherever it stands: moved and turned
copies of a track give the same success within 3 points over 100 episodes."""

from __future__ import annotations

import math

import pytest

from icarus import make_env
from icarus.evaluation import evaluate, summarize
from icarus.policies.loader import SHIPPED_PILOTS, load_policy, shipped_pilots
from icarus.tracks import get_track


def _success(track, episodes: int = 100, seed: int = 7) -> float:
    results = evaluate(
        lambda n: make_env("mujoco", track, num_envs=n, seed=seed, observation="gate_frame",
                           episode_time=30.0),
        lambda env: load_policy("generalist", env, warn=lambda m: None),
        episodes=episodes, seed=seed)
    return summarize(results, {})["metrics"]["success_rate_pct"]


def test_the_generalist_is_shipped_for_the_gate_frame_observation():
    assert "generalist" in SHIPPED_PILOTS
    entry = next(p for p in shipped_pilots() if p["name"] == "generalist")
    assert entry["observation"] == "gate_frame" and entry["track"] == "generated"


@pytest.mark.parametrize("name", ["gen-seed1000003", "straight-3"])
def test_moving_and_turning_the_track_leaves_the_success_unchanged(name):
    """The issue's test: translated by 20 m and turned by 90 degrees, within 3 points; and
    the horizontal moves that broke the first pilot (2 m sideways, 20 m back). A move up is
    not a symmetry (the altitude is observed: the ground is an obstacle); its figure is in
    docs/results.md."""
    track = get_track(name)
    base = _success(track)
    assert base >= 50.0, base  # a pilot that flies neither copy would pass the comparison
    moved = [track.transformed((20.0, 0.0, 0.0), math.pi / 2, name=f"{name}-turned"),
             track.transformed((0.0, 2.0, 0.0), 0.0, name=f"{name}-side"),
             track.transformed((-20.0, 0.0, 0.0), 0.0, name=f"{name}-back")]
    for t in moved:
        assert abs(_success(t) - base) <= 3.0, (t.name, base)
