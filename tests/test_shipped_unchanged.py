"""Every shipped pilot flies number for number as the committed reference says.

The reference (tests/data/shipped-evals.json) was written by
benchmarks/shipped_evals.py; a refactor leaves every report value equal, including
the summed episode reward, which any change to the physics, the observation or the
race logic moves. A change meant to alter flights regenerates the file and says so.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = json.loads((ROOT / "tests" / "data" / "shipped-evals.json").read_text())
sys.path.insert(0, str(ROOT / "benchmarks"))


def test_the_reference_covers_every_shipped_pilot():
    from icarus.policies.loader import SHIPPED_PILOTS

    assert sorted(REFERENCE) == sorted(SHIPPED_PILOTS)


@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_a_shipped_pilot_flies_as_its_reference(name, tmp_path):
    from typer.testing import CliRunner

    from icarus.cli import app

    out = tmp_path / "eval.json"
    args = REFERENCE[name]["args"] + ["--json", str(out)]
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(out.read_text())
    assert report["episodes"] == REFERENCE[name]["episodes"]
    assert report["metrics"] == REFERENCE[name]["metrics"], (
        f"{name} flies differently from tests/data/shipped-evals.json; if that is meant, "
        "regenerate it with benchmarks/shipped_evals.py and say why in the commit")
