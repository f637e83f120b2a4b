"""docs/architecture.md's jobs table names every file of the package, and no file that
is gone; no module is over 500 lines without a reason written at its top."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("icarus", "backends", "policies", "curriculum")
MAX_LINES = 500


def package_files() -> set[str]:
    files = set()
    for folder in FOLDERS:
        for path in (ROOT / folder).rglob("*.py"):
            if path.name not in ("__init__.py", "__main__.py"):
                files.add(path.relative_to(ROOT).as_posix())
    return files


def table_files() -> set[str]:
    text = (ROOT / "docs" / "architecture.md").read_text()
    section = text.split("## Where each job lives", 1)[1].split("\n## ", 1)[0]
    named = set()
    for row in section.splitlines():
        if not row.startswith("| ") or row.startswith("| job") or row.startswith("| ---"):
            continue
        room = row.rstrip("|").rsplit("|", 1)[1]
        folder = None
        for name in re.findall(r"`([^`]+)`", room):
            if "/" in name:
                folder = name.rsplit("/", 1)[0]
                named.add(name)
            elif name.endswith(".py") and folder:
                named.add(f"{folder}/{name}")  # `model.py, rate.py`: same folder
    return {n for n in named if n.endswith(".py")} | {n.rstrip("/") for n in named
                                                       if n.endswith("/")}


def test_every_package_file_is_in_the_jobs_table():
    missing = sorted(package_files() - table_files())
    assert not missing, f"files docs/architecture.md does not place: {missing}"


def test_the_jobs_table_names_no_file_that_is_gone():
    gone = sorted(n for n in table_files() if not (ROOT / n).exists())
    assert not gone, f"docs/architecture.md names files that do not exist: {gone}"


def test_no_long_module_without_a_reason():
    long = []
    for name in sorted(package_files()):
        lines = (ROOT / name).read_text().splitlines()
        if len(lines) > MAX_LINES and not any("Why this module is long" in line
                                              for line in lines[:40]):
            long.append(f"{name} ({len(lines)} lines)")
    assert not long, ("modules over 500 lines without a 'Why this module is long' note in "
                      f"their docstring: {long}")


def test_every_package_folder_is_installed():
    """pyproject.toml lists packages by name: a new folder missing there imports in an
    editable checkout and is absent from a wheel."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    prefix = {"icarus": "icarus", "backends": "icarus.backends",
              "policies": "icarus.policies", "curriculum": "icarus.curriculum"}
    found = set()
    for folder in FOLDERS:
        for init in (ROOT / folder).rglob("__init__.py"):
            parts = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join([prefix[folder], *parts]))
    assert not found - listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
