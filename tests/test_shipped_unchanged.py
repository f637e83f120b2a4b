"""Every shipped pilot flies number for number as the committed reference says.

The reference (tests/data/shipped-evals.json) was written by
benchmarks/shipped_evals.py; a refactor leaves every report value equal, including
the summed episode reward, which any change to the physics, the observation or the
race logic moves. A change meant to alter flights regenerates the file and says so.

Equal means equal to a relative 1e-3 (``REL``), counts and rates included: the same code
on another CPU (another BLAS kernel for the pilot's matrix products, another libm) rounds
differently, and a long flight carries that on. Seen on an AMD EPYC against the Intel
machine that wrote the file, with the code of 3d7442a as well as later: the pretrained
pilot's mean speed off in the 9th digit, the generalist's summed reward by 2e-4 of it
(its success and gates equal).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: how far a figure may round away on another CPU (module docstring)
REL = 1e-3
REFERENCE = json.loads((ROOT / "tests" / "data" / "shipped-evals.json").read_text())
sys.path.insert(0, str(ROOT / "benchmarks"))


def _close(got, want) -> bool:
    """``got == want`` with numbers equal to a relative ``REL`` (nested dicts and lists)."""
    if isinstance(want, dict):
        return (isinstance(got, dict) and got.keys() == want.keys()
                and all(_close(got[k], want[k]) for k in want))
    if isinstance(want, list):
        return (isinstance(got, list) and len(got) == len(want)
                and all(_close(g, w) for g, w in zip(got, want, strict=True)))
    if isinstance(want, float) and isinstance(got, int | float):
        return got == pytest.approx(want, rel=REL, abs=1e-12)
    return got == want


def test_close_tells_a_rounding_from_a_changed_flight():
    assert _close({"a": [1.0, {"b": 2.0}]}, {"a": [1.0 + 1e-9, {"b": 2.0}]})
    assert not _close({"a": [1.0, {"b": 2.0}]}, {"a": [1.0, {"b": 2.01}]})
    assert not _close({"a": 3}, {"a": 4})
    assert not _close({"a": 1.0}, {"a": 1.0, "b": 1.0})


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
    assert _close(report["metrics"], REFERENCE[name]["metrics"]), (
        f"{name} flies differently from tests/data/shipped-evals.json; if that is meant, "
        "regenerate it with benchmarks/shipped_evals.py and say why in the commit")
