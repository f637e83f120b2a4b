"""The README's commands work: the two Quickstart targets exist, the examples run."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"```bash\n(.*?)```", README, flags=re.S)


def commands(block: str) -> list[str]:
    lines = [line.split("#")[0].strip() for line in block.splitlines()]
    return [line for line in lines if line]


def test_quickstart_is_exactly_make_demo_and_make_test():
    assert commands(BLOCKS[0]) == ["make demo", "make test"]


def test_ci_runs_the_readme_test_command():
    """.ci/run (read, not run: it may install PostgreSQL) ends with the README's test
    command, sets ICARUS_CI=1 before it, and stops on a failed install instead of hiding it."""
    text = (ROOT / ".ci" / "run").read_text()
    lines = [line.split("#")[0].strip() for line in text.splitlines()]
    lines = [line for line in lines if line]
    assert lines[0].startswith("set -e")
    assert lines[-1] == commands(BLOCKS[0])[1]  # make test
    assert "make test-slow" in lines  # the tests marked slow: checked in CI as well
    assert lines.index("export ICARUS_CI=1") < len(lines) - 1
    install = next(i for i, line in enumerate(lines) if "apt-get install" in line)
    assert "|| echo" not in text and "|| true" not in text  # no failure swallowed
    assert "exit 1" in lines[install:install + 4]  # a failed install stops the run


def test_ci_makes_a_hidden_skip_fail(monkeypatch):
    import pytest
    from ci import missing

    monkeypatch.setenv("ICARUS_CI", "1")
    with pytest.raises(pytest.fail.Exception, match="no server"):
        missing("no server")
    monkeypatch.delenv("ICARUS_CI")
    with pytest.raises(pytest.skip.Exception):
        missing("no server")


def test_make_targets_exist():
    for target in ("demo", "test", "test-slow"):
        proc = subprocess.run(["make", "-n", target], cwd=ROOT, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_readme_icarus_examples_run(tmp_path):
    examples = [c for block in BLOCKS[1:] for c in commands(block) if c.startswith("icarus ")]
    assert examples, "the README shows icarus commands"
    for line in examples:
        args = shlex.split(line)[1:]
        proc = subprocess.run([sys.executable, "-m", "icarus.cli", *args], cwd=tmp_path,
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"{line}\n{proc.stdout}\n{proc.stderr}"


def test_readme_python_example_runs():
    code = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert code
    for snippet in code:
        exec(compile(snippet, "README.md", "exec"), {})


def test_readme_links_stay_inside_the_repository():
    """A user who clones the repository has every page the README points at."""
    links = re.findall(r"\]\(([^)#]+)", README)
    assert links
    for link in links:
        if link.startswith(("http://", "https://")):
            continue
        target = (ROOT / link).resolve()
        assert ROOT in target.parents or target == ROOT, f"{link} leaves the repository"
        assert target.exists(), f"{link} does not exist"
