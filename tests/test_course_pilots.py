"""The shipped course pilots of the racing benchmark fly their own course and drone from
the track's start, by name, as their files say (docs/results.md, "Racing")."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from passmark import pass_mark
from typer.testing import CliRunner

from icarus.cli import app
from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta

COURSE_PILOTS = [name for name in SHIPPED_PILOTS
                 if pilot_file_meta(name).get("track") in ("split-s", "circle-8",
                                                           "grandprix-17")
                 and pilot_file_meta(name).get("observation") != "deployable"
                 # pilots for a third-party simulator have their own tests (test_crazyflow.py)
                 and "crazyflow" not in pilot_file_meta(name).get("intended_for", [])]
RACING = Path(__file__).parents[1] / "benchmarks" / "results" / "racing.json"
EPISODES = 8


def recorded_rate(name: str) -> float:
    """The pilot's lowest success over the eval seeds of the racing benchmark (a fraction)."""
    for row in json.loads(RACING.read_text())["rows"]:
        if name in row["pilots"]:
            return min(m["success_rate_pct"] for m in row["pilots"][name].values()) / 100
    raise AssertionError(f"{name} is not in {RACING.name}: re-run benchmarks/racing.py")


def test_a_course_pilot_ships_for_each_benchmark_course():
    courses = {pilot_file_meta(n)["track"] for n in COURSE_PILOTS}
    assert courses == {"split-s", "circle-8", "grandprix-17"}
    for name in COURSE_PILOTS:
        meta = pilot_file_meta(name)
        assert meta["command"].startswith("icarus train --config configs/racing/")
        assert name == f"{meta['track']}-{meta['drone']}"


@pytest.mark.parametrize("name", COURSE_PILOTS)
def test_a_course_pilot_flies_its_course_by_name(name, tmp_path):
    out = tmp_path / "eval.json"
    result = CliRunner().invoke(app, ["eval", "--policy", name, "--episodes", str(EPISODES),
                                      "--seed", "0", "--json", str(out), "--quiet"],
                                catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    meta = pilot_file_meta(name)
    assert (report["track"], report["drone"]) == (meta["track"], meta["drone"])
    # the pass mark a pilot at its recorded rate misses with probability < 1e-3 (8 of 8 for
    # a pilot recorded at 100 %); a broken export or the wrong course, drone or start flies 0 %
    successes = round(report["metrics"]["success_rate_pct"] * EPISODES / 100)
    assert successes >= pass_mark(recorded_rate(name), EPISODES), report["metrics"]
