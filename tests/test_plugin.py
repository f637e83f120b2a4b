"""An out-of-tree backend package is found through its entry point, untouched here.

``tests/plugin_backend`` is a separate distribution (its own pyproject.toml)
declaring ``toy = "icarus_toy_backend:ToyPhysics"`` in the ``icarus.backends``
group. The fast tests make it visible the way an installed package is:
a ``.dist-info`` directory with its ``entry_points.txt`` (generated from that
pyproject.toml) on ``sys.path``, which is where ``importlib.metadata``
looks. The slow test builds and installs it with pip into a temporary
target. Both leave nothing behind: ``sys.path``, ``sys.modules`` and the
registry are restored, and all files live in pytest's tmp_path.
"""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from icarus.cli import app
from icarus.registry import BACKEND_GROUP, backend_names, get_backend

PLUGIN_DIR = Path(__file__).parent / "plugin_backend"
PLUGIN_MODULE = "icarus_toy_backend"


def _write_dist_info(site: Path) -> str:
    """Metadata as pip would install it, from the plugin's pyproject.toml; its name."""
    project = tomllib.loads((PLUGIN_DIR / "pyproject.toml").read_text())["project"]
    name, version = project["name"], project["version"]
    dist = site / f"{name.replace('-', '_')}-{version}.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n"
    )
    lines = []
    for group, entries in project["entry-points"].items():
        lines.append(f"[{group}]")
        lines += [f"{key} = {value}" for key, value in entries.items()]
    (dist / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return name


def _forget_plugin_modules() -> None:
    for mod in [m for m in sys.modules if m == PLUGIN_MODULE or m.startswith(PLUGIN_MODULE + ".")]:
        del sys.modules[mod]


@pytest.fixture
def toy_site(tmp_path: Path):
    """A site directory where the toy backend looks installed, on sys.path for the test."""
    assert "toy" not in backend_names(), "a toy backend is already installed"
    site = tmp_path / "site"
    _write_dist_info(site)
    saved, saved_bytecode = list(sys.path), sys.dont_write_bytecode
    sys.path[:0] = [str(site), str(PLUGIN_DIR)]
    sys.dont_write_bytecode = True  # no __pycache__ left in tests/plugin_backend
    try:
        yield site
    finally:
        sys.path[:] = saved
        sys.dont_write_bytecode = saved_bytecode
        _forget_plugin_modules()
        assert "toy" not in backend_names()


def _plugin_env(site: Path) -> dict[str, str]:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site), str(PLUGIN_DIR), *filter(None, [env.get("PYTHONPATH")])]
    )
    return env


def test_entry_point_is_found_by_the_registry(toy_site: Path) -> None:
    assert {"mujoco", "pybullet", "toy"} <= set(backend_names())
    cls = get_backend("toy")
    assert cls.__module__ == PLUGIN_MODULE and cls.backend_name == "toy"


def test_cli_lists_and_flies_the_plugin(toy_site: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    listing = runner.invoke(app, ["backends", "--json"])
    assert listing.exit_code == 0, listing.output
    assert json.loads(listing.output)["toy"] == "icarus_toy_backend:ToyPhysics"

    report_path = tmp_path / "toy.json"
    result = runner.invoke(app, ["eval", "--policy", "scripted", "--backend", "toy",
                                 "--track", "straight-3", "--episodes", "3", "--seed", "0",
                                 "--json", str(report_path), "--quiet"])
    assert result.exit_code == 0, result.output
    report = json.loads(report_path.read_text())
    assert report["backend"] == "toy"
    assert report["metrics"]["success_rate_pct"] == 100.0


def test_plugin_in_a_fresh_process(toy_site: Path) -> None:
    """What a user does: a new `icarus` process sees the package on its path."""
    cmd = [sys.executable, "-m", "icarus.cli", "backends", "--json"]
    out = subprocess.run(cmd, env=_plugin_env(toy_site), capture_output=True, text=True,
                         timeout=120, check=True)
    assert json.loads(out.stdout)["toy"] == "icarus_toy_backend:ToyPhysics"


@pytest.mark.slow
def test_plugin_builds_and_installs_with_pip(tmp_path: Path) -> None:
    """The package's pyproject.toml is a real one: pip builds it and its entry point works."""
    source = tmp_path / "src"  # build from a copy: setuptools writes build/ and egg-info
    shutil.copytree(PLUGIN_DIR, source, ignore=shutil.ignore_patterns("__pycache__"))
    target = tmp_path / "target"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
         "--no-build-isolation", "--target", str(target), str(source)],
        check=True, capture_output=True, text=True, timeout=300,
    )
    entry_points = next(target.glob("icarus_toy_backend-*.dist-info")) / "entry_points.txt"
    assert f"[{BACKEND_GROUP}]" in entry_points.read_text()
    env = dict(os.environ, PYTHONPATH=str(target))
    out = subprocess.run(
        [sys.executable, "-m", "icarus.cli", "eval", "--backend", "toy", "--track", "straight-3",
         "--episodes", "1", "--json", str(tmp_path / "r.json"), "--quiet"],
        env=env, capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "r.json").read_text())["metrics"]["success_rate_pct"] == 100.0
    assert "toy" not in backend_names()  # installed into tmp_path only, not this venv


def test_backends_guide_shows_the_tested_code() -> None:
    """docs/backends.md reproduces the plugin package verbatim."""
    guide = (Path(__file__).parents[1] / "docs" / "backends.md").read_text()
    for path in ("pyproject.toml", "icarus_toy_backend/__init__.py"):
        assert (PLUGIN_DIR / path).read_text() in guide, f"docs/backends.md is out of date: {path}"


@pytest.mark.parametrize("error", ["ImportError('no module jax')", "RuntimeError('no GPU')",
                                   "SyntaxError('bad plugin')"])
def test_a_plugin_that_fails_to_import_is_one_line(tmp_path, monkeypatch, error) -> None:
    from importlib import metadata

    from icarus import registry

    (tmp_path / "broken_plugin.py").write_text(f"raise {error}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    entry = metadata.EntryPoint("broken", "broken_plugin:Env", registry.BACKEND_GROUP)
    monkeypatch.setattr(registry, "_entry_points", lambda: {"broken": entry})
    from typer.testing import CliRunner

    from icarus.cli import app

    result = CliRunner().invoke(app, ["check-backend", "broken"])
    from icarus.errors import IcarusUserError

    assert isinstance(result.exception, IcarusUserError), result.output
    message = str(result.exception)
    assert "broken_plugin:Env" in message and error.split("(")[0] in message
    assert "\n" not in message
