"""Every figure docs/results.md and README.md cite from a JSON equals the number in it.

A cited figure is written as the number (and its unit), then the file and the key path
in one code span in brackets:

    lap 1.10 s [`straight3.json:eval.100.avg_lap_time`]

The file is a name under benchmarks/results/ or a path from the repository root. The key
path walks the JSON with dots; a list is entered by index (``rows.0``) or by the fields of
the element wanted (``results.[backend=mujoco,num_envs=256,mode=batched]``); a trailing
``*100`` scales a fraction to a percentage. Each citation must name a committed file
measured on a clean tree (``"clean": true``, see ``icarus.bench.provenance``), and the
quoted number must be the JSON's to the printed rounding. A result measured on uncommitted
code (``"clean": false``) may be named in the docs only on a line that says it is not
citable.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("docs/results.md", "README.md")
CITATION = re.compile(
    r"(?P<num>[-+]?\d[\d,]*(?:\.\d+)?)(?:\s?[%a-zA-Z/^-]+)?\**\s*"
    r"\[`(?P<file>[\w./-]+\.json):(?P<key>[^`]+)`\]")
ANY_CITATION = re.compile(r"\[`[\w./-]+\.json:[^`]+`\]")


def _path(name: str) -> Path:
    return ROOT / name if "/" in name else ROOT / "benchmarks" / "results" / name


def _walk(data, key: str):
    """The value at ``key`` (see the module docstring for the syntax)."""
    scale = 1.0
    if "*" in key:
        key, factor = key.rsplit("*", 1)
        scale = float(factor)
    node = data
    for part in re.findall(r"\[[^\]]*\]|[^.\[\]]+", key):
        if part.startswith("["):
            wanted = dict(pair.split("=", 1) for pair in part[1:-1].split(","))
            matches = [item for item in node
                       if all(str(item.get(k)) == v for k, v in wanted.items())]
            if len(matches) != 1:
                raise KeyError(f"{part}: {len(matches)} elements match")
            node = matches[0]
        elif isinstance(node, list):
            node = node[int(part)]
        else:
            node = node[part]
    if not isinstance(node, (int, float)) or isinstance(node, bool):
        raise KeyError(f"{key} is {node!r}, not a number")
    return node * scale


def _agrees(quoted: str, value: float) -> bool:
    """``quoted`` is ``value`` as printed: within half a unit of its last digit."""
    text = quoted.replace(",", "")
    decimals = len(text.split(".")[1]) if "." in text else 0
    return abs(float(text) - value) <= 0.5 * 10.0 ** -decimals * (1 + 1e-9) + 1e-12


def _citations():
    for doc in DOCS:
        text = (ROOT / doc).read_text()
        found = list(CITATION.finditer(text))
        for match in found:
            yield f"{doc}:{text.count(chr(10), 0, match.start()) + 1}", match
        # a citation the pattern cannot read (no number before it) is a typo
        starts = {m.start("file") - 2 for m in found}
        for other in ANY_CITATION.finditer(text):
            line = text.count("\n", 0, other.start()) + 1
            assert other.start() in starts, f"{doc}:{line}: a citation with no number before it"


def _committed(path: Path) -> bool:
    rel = str(path.relative_to(ROOT))
    tracked = subprocess.run(["git", "ls-files", "--error-unmatch", rel], cwd=ROOT,
                             capture_output=True).returncode == 0
    unchanged = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", rel], cwd=ROOT,
                               capture_output=True).returncode == 0
    return tracked and unchanged


def _git_available() -> bool:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT,
                              capture_output=True).returncode == 0
    except OSError:
        return False


def test_every_cited_figure_is_the_number_in_its_committed_clean_json():
    if not _git_available():
        pytest.skip("not a git checkout: whether a file is committed cannot be told")
    cited = list(_citations())
    assert len(cited) >= 40, "docs/results.md cites its headline figures from their JSON"
    assert any(where.startswith("README.md") for where, _ in cited)
    problems = []
    for where, match in cited:
        path = _path(match["file"])
        if not path.is_file():
            problems.append(f"{where}: {match['file']} does not exist")
            continue
        if not _committed(path):
            problems.append(f"{where}: {match['file']} is not committed as it is")
        data = json.loads(path.read_text())
        if data.get("clean") is not True:
            problems.append(f"{where}: {match['file']} was measured on uncommitted code")
        try:
            value = _walk(data, match["key"])
        except (KeyError, IndexError, ValueError, TypeError, AttributeError) as error:
            problems.append(f"{where}: {match['file']}:{match['key']}: {error}")
            continue
        if not _agrees(match["num"], value):
            problems.append(f"{where}: quotes {match['num']}, {match['file']}:{match['key']} "
                            f"is {value}")
    assert not problems, "\n".join(problems)


def test_results_measured_on_uncommitted_code_are_named_only_as_not_citable():
    dirty = [path.name for path in sorted((ROOT / "benchmarks" / "results").glob("*.json"))
             if json.loads(path.read_text()).get("clean") is not True]
    for doc in DOCS:
        for number, line in enumerate((ROOT / doc).read_text().splitlines(), 1):
            for name in dirty:
                if name in line:
                    assert "not citable" in line, f"{doc}:{number} names {name}: {line}"


@pytest.mark.parametrize(("quoted", "value", "ok"), [
    ("97.0", 97.04, True), ("97.0", 97.06, False), ("1,543", 1543.4, True),
    ("1.10", 1.0968, True), ("1.10", 1.094, False), ("86", 85.9, True), ("86", 85.4, False)])
def test_rounding_rule(quoted, value, ok):
    assert _agrees(quoted, value) is ok


def test_key_paths():
    data = {"rows": [{"a": 1, "b": "x", "v": 0.5}, {"a": 2, "b": "x", "v": 0.25}],
            "m": {"100": {"s": 3}}}
    assert _walk(data, "rows.1.v") == 0.25
    assert _walk(data, "rows.[a=2,b=x].v*100") == 25.0
    assert _walk(data, "m.100.s") == 3
    with pytest.raises(KeyError):
        _walk(data, "rows.[b=x].v")  # two match: ambiguous
    line = "lap **1.10 s** [`straight3.json:eval.100.avg_lap_time`] and 97 % [`r.json:a.b`]"
    found = [(m["num"], m["file"], m["key"]) for m in CITATION.finditer(line)]
    assert found == [("1.10", "straight3.json", "eval.100.avg_lap_time"),
                     ("97", "r.json", "a.b")]
