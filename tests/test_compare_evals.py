"""benchmarks/compare_evals.py: two evaluations of the same tracks, paired track by track."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parents[1] / "benchmarks" / "compare_evals.py"


def _report(path: Path, success: list[bool], first: int = 3_000_000) -> Path:
    n = len(success)
    path.write_text(json.dumps({"per_track": {
        "track": list(range(first, first + n)), "success": success,
        "gates_passed": [3] * n, "gates_to_pass": [3] * n,
        "crash_cause": ["none" if s else "gate_frame" for s in success]}}))
    return path


def _run(*args: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=60)


def test_the_pairs_and_the_sign_test(tmp_path):
    a = [True] * 80 + [False] * 12 + [True] * 2 + [False] * 6    # 82 %
    b = [True] * 80 + [True] * 12 + [False] * 2 + [False] * 6    # 92 %
    out = _run(_report(tmp_path / "a.json", a), _report(tmp_path / "b.json", b))
    assert out.returncode == 0, out.stderr
    assert "both 80, a.json only 2, b.json only 12, neither 6" in out.stdout
    # P(X <= 2 | n = 14, 1/2) = (1 + 14 + 91) / 2^14, two-sided
    p = 2 * (1 + 14 + 91) / 2**14
    assert "82.0 % -> 92.0 % (+10.0 points" in out.stdout and f"p = {p:.3g}" in out.stdout


@pytest.mark.parametrize("case", ["other tracks", "no columns"])
def test_reports_that_do_not_pair_are_refused_by_name(tmp_path, case):
    a = _report(tmp_path / "a.json", [True, False])
    if case == "other tracks":
        b = _report(tmp_path / "b.json", [True, False], first=1_000_000)
        message = "different tracks"
    else:
        b = tmp_path / "b.json"
        b.write_text(json.dumps({"metrics": {}}))
        message = "b.json has no per_track columns"
    out = _run(a, b)
    assert out.returncode == 1 and message in out.stderr and "Traceback" not in out.stderr
