"""The shipped pilots without pose fly by name with the deployable observation and the
camera they trained with, and straight-3's flies from rendered frames (docs/results.md,
"Pilots without pose")."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from icarus.cli import app
from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta

DEPLOYABLE = [n for n in SHIPPED_PILOTS if pilot_file_meta(n).get("observation") == "deployable"]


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
    # 100 % over 2 x 100 laps (results.md); a broken export or observation flies 0 %
    assert report["metrics"]["success_rate_pct"] >= 75.0, report["metrics"]


def test_the_circle_8_pilot_flies_its_first_gates(tmp_path):
    report = _eval(tmp_path, "--policy", "circle-8-deployable", "--episodes", "8")
    assert report["track"] == "circle-8"
    # it does not finish a lap from the start (results.md): 3 of 8 gates on average; an
    # untrained or mis-fed network passes at most the first
    assert report["metrics"]["avg_gates_passed"] >= 2.0, report["metrics"]


@pytest.mark.slow
def test_the_straight_3_pilot_flies_from_rendered_frames(tmp_path):
    report = _eval(tmp_path, "--policy", "straight-3-deployable", "--episodes", "2",
                   "--from-frames")
    assert "--from-frames" in report["env_config"]
    assert report["metrics"]["success_rate_pct"] >= 50.0, report["metrics"]
