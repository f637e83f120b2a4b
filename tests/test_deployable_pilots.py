"""The shipped pilots without pose fly by name with the deployable observation and the
camera they trained with, and straight-3's flies from rendered frames (docs/results.md,
"Pilots without pose")."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from passmark import pass_mark
from typer.testing import CliRunner

from icarus.cli import app
from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta

DEPLOYABLE = [n for n in SHIPPED_PILOTS if pilot_file_meta(n).get("observation") == "deployable"]
RESULTS = Path(__file__).parents[1] / "benchmarks" / "results" / "deployable.json"


def _recorded(student: str, key: str = "student_metrics") -> list[dict]:
    """The student's metrics per eval seed in the committed deployable benchmark."""
    for row in json.loads(RESULTS.read_text())["rows"]:
        if row["student"] == student:
            return list(row[key].values())
    raise AssertionError(f"{student} is not in {RESULTS.name}")


def _successes(report: dict) -> int:
    return round(report["metrics"]["success_rate_pct"] * report["episodes"] / 100)


def _eval(tmp_path, *args):
    out = tmp_path / "eval.json"
    result = CliRunner().invoke(app, ["eval", *args, "--seed", "0", "--json", str(out),
                                      "--quiet"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(out.read_text())


def test_the_deployable_pilots_are_listed_with_their_observation():
    result = CliRunner().invoke(app, ["pilots", "--json"], catch_exceptions=False)
    listed = {p["name"]: p for p in json.loads(result.output)}
    assert {"straight-3-deployable", "circle-8-deployable"} <= set(DEPLOYABLE)
    for name in DEPLOYABLE:
        assert listed[name]["observation"] == "deployable"
        meta = pilot_file_meta(name)
        assert meta["method"] == "dagger" and meta["env_defaults"]["camera"]["dropout"] > 0
        assert meta["command"].startswith("icarus train --config configs/deployable/")


def test_the_straight_3_pilot_flies_by_name_with_its_camera(tmp_path):
    report = _eval(tmp_path, "--policy", "straight-3-deployable", "--episodes", "8")
    assert report["track"] == "straight-3"
    # recorded at 100 % of 2 x 100 laps: every one of 8 (a broken export flies 0 %)
    rate = min(m["success_rate_pct"] for m in _recorded("straight-3-deployable")) / 100
    assert _successes(report) >= pass_mark(rate, 8), report["metrics"]


def test_the_circle_8_pilot_flies_its_first_gates(tmp_path):
    report = _eval(tmp_path, "--policy", "circle-8-deployable", "--episodes", "8")
    assert report["track"] == "circle-8"
    # it does not finish a lap from the start (results.md); each gate is held to the share
    # of episodes that reached it in the benchmark (the lower seed), with a binomial margin
    # (1e-3 over all gates together); an untrained or mis-fed network passes at most the first
    recorded = _recorded("circle-8-deployable")
    reach = report["metrics"]["gate_reach_pct"]
    for gate, pct in enumerate(reach):
        rate = min(m["gate_reach_pct"][gate] for m in recorded) / 100
        reached = round(pct * 8 / 100)
        assert reached >= pass_mark(rate, 8, risk=1e-3 / len(reach)), (gate, report["metrics"])


@pytest.mark.slow
def test_the_straight_3_pilot_flies_from_rendered_frames(tmp_path):
    report = _eval(tmp_path, "--policy", "straight-3-deployable", "--episodes", "8",
                   "--from-frames")
    assert "--from-frames" in report["env_config"]
    # recorded at 70 % / 60 % from frames: 8 episodes make a pass mark of 1 (2 made none)
    rate = min(m["success_rate_pct"]
               for m in _recorded("straight-3-deployable", "student_frames_metrics")) / 100
    assert _successes(report) >= pass_mark(rate, 8), report["metrics"]
