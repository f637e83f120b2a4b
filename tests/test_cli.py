"""The command line: listings, eval reports, and one-line errors with exit status 2."""

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from icarus.cli import app

runner = CliRunner()


def icarus_cli(*args: str) -> subprocess.CompletedProcess:
    """Run the real entry point, as a user would."""
    return subprocess.run([sys.executable, "-m", "icarus.cli", *args], capture_output=True,
                          text=True, timeout=300)


def test_backends_lists_mujoco():
    result = runner.invoke(app, ["backends", "--json"])
    assert result.exit_code == 0
    assert json.loads(result.stdout)["mujoco"] == "icarus.backends.mujoco:MujocoPhysics"


def test_tracks_list_and_show():
    listing = runner.invoke(app, ["tracks", "--json"])
    assert listing.exit_code == 0 and "circle-N" in json.loads(listing.stdout)
    shown = runner.invoke(app, ["tracks", "show", "circle-8", "--json"])
    assert shown.exit_code == 0
    assert len(json.loads(shown.stdout)["gates"]) == 8
    table = runner.invoke(app, ["tracks", "show", "split-s"])
    assert table.exit_code == 0 and "1.42" in table.stdout


def test_tracks_show_toml_round_trips(tmp_path):
    result = runner.invoke(app, ["tracks", "show", "slalom-4", "--toml"])
    path = tmp_path / "slalom.toml"
    path.write_text(result.stdout)
    again = runner.invoke(app, ["tracks", "show", str(path), "--json"])
    assert again.exit_code == 0 and len(json.loads(again.stdout)["gates"]) == 4


def test_eval_writes_the_report(tmp_path):
    out = tmp_path / "out.json"
    result = runner.invoke(app, ["eval", "--policy", "scripted", "--backend", "mujoco",
                                 "--track", "straight-3", "--episodes", "4", "--seed", "0",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.stdout
    report = json.loads(out.read_text())
    assert report["episodes"] == 4
    m = report["metrics"]
    for key in ("gates_completed_pct", "success_rate_pct", "crash_rate_pct", "avg_lap_time",
                "avg_speed_at_gates", "gate_reach_pct"):
        assert key in m
    assert m["success_rate_pct"] == 100.0 and m["gate_reach_pct"] == [100.0] * 3
    assert "success rate" in result.stdout


def test_a_course_pilot_flies_its_own_course_and_drone_by_default(tmp_path):
    """A pilot file made for one course flies that course, its drone and its episode time
    from the track's start unless told otherwise; flags still win."""
    from pathlib import Path

    from icarus.policies.export import ship_pilot
    from icarus.policies.loader import PILOTS_DIR

    pilot = ship_pilot(PILOTS_DIR / "straight3.npz", tmp_path / "course.npz", command="test",
                       track="split-s", env_defaults={"drone": "aigp", "episode_time": 5.0})
    out = tmp_path / "out.json"
    result = runner.invoke(app, ["eval", "--policy", str(pilot), "--episodes", "2",
                                 "--json", str(out), "--quiet"])
    assert result.exit_code == 0, result.stdout
    report = json.loads(out.read_text())
    assert (report["track"], report["drone"], report["episode_time"]) == ("split-s", "aigp", 5.0)
    result = runner.invoke(app, ["eval", "--policy", str(pilot), "--episodes", "2",
                                 "--track", "straight-3", "--drone", "racer", "--json", str(out),
                                 "--quiet"])
    assert result.exit_code == 0, result.stdout
    report = json.loads(out.read_text())
    assert (report["track"], report["drone"]) == ("straight-3", "racer")
    assert Path(pilot).is_file()
    result = runner.invoke(app, ["eval", "--policy", str(pilot), "--episodes", "1",
                                 "--episode-time", "9", "--quiet"])
    assert result.exit_code == 0, result.output
    assert "trained with 5 s episodes" in result.output and "--episode-time 9" in result.output


def test_ship_pilot_refuses_what_is_not_a_pilot_file(tmp_path):
    from icarus.errors import IcarusUserError
    from icarus.policies.export import ship_pilot

    with pytest.raises(IcarusUserError, match="not a weights-only pilot"):
        ship_pilot(tmp_path / "model.zip", tmp_path / "x.npz", command="test")


@pytest.mark.parametrize(
    "args, expected",
    [
        (["eval", "--backend", "mujco"], "did you mean 'mujoco'"),
        (["eval", "--track", "strait-3"], "did you mean 'straight-3'"),
        (["eval", "--policy", "scriptd"], "did you mean 'scripted'"),
        (["tracks", "show", "nowhere.toml"], "does not exist"),
        (["eval", "--config", "missing.toml"], "does not exist"),
        (["check-backend", "bullet"], "valid choices"),
    ],
)
def test_user_errors_are_one_line_and_exit_2(args, expected):
    proc = icarus_cli(*args)
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_bad_config_file_names_file_and_key(tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text("[env]\nepisode_time = -3\nphysics_hzz = 10\n")
    proc = icarus_cli("eval", "--config", str(path), "--episodes", "1")
    assert proc.returncode == 2
    assert str(path) in proc.stderr and "episode_time" in proc.stderr
    assert "physics_hzz" in proc.stderr and "unknown key" in proc.stderr


def test_check_backend_passes_on_mujoco():
    result = runner.invoke(app, ["check-backend", "mujoco", "--check", "hover",
                                 "--check", "free_fall"])
    assert result.exit_code == 0, result.stdout
    assert result.stdout.count("PASS") == 2


def test_check_backend_exits_non_zero_on_a_failure(tmp_path, monkeypatch):
    """A backend whose hover drifts fails the hover check, and the real CLI exits 1."""
    plugin = tmp_path / "sinking_backend.py"
    plugin.write_text(
        "from icarus.backends.mujoco import MujocoPhysics\n"
        "class Sinking(MujocoPhysics):\n"
        "    def step(self, command):\n"
        "        command = command.copy()\n"
        "        command[:, 0] *= 0.9\n"
        "        super().step(command)\n"
    )
    dist = tmp_path / "sinking-0.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: sinking\nVersion: 0.0\n")
    (dist / "entry_points.txt").write_text("[icarus.backends]\nsinking = sinking_backend:Sinking\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path)}
    proc = subprocess.run([sys.executable, "-m", "icarus.cli", "check-backend", "sinking",
                           "--check", "hover", "--check", "spaces"], capture_output=True,
                          text=True, env=env, timeout=120)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "FAIL hover" in proc.stdout and "PASS spaces" in proc.stdout


def test_check_backend_parity_option():
    result = runner.invoke(app, ["check-backend", "pybullet", "--check", "spaces", "--parity"])
    assert result.exit_code == 0, result.stdout
    assert "parity" in result.stdout and "vs mujoco" in result.stdout


@pytest.mark.parametrize("args, expected", [
    (["eval", "--episodes", "0"], "Invalid value for '--episodes'"),
    (["eval", "--bogus"], "No such option: --bogus"),
])
def test_usage_errors_are_clicks_message_and_exit_2(args, expected):
    proc = icarus_cli(*args)
    assert proc.returncode == 2
    assert expected in proc.stderr and "Traceback" not in proc.stderr


def test_pilots_lists_the_shipped_pilots_and_each_flies():
    result = runner.invoke(app, ["pilots", "--json"])
    assert result.exit_code == 0
    entries = json.loads(result.stdout)
    assert {e["name"] for e in entries} >= {"pretrained", "crazyflow-straight3", "generalist"}
    for e in entries:
        assert set(e) >= {"name", "drone", "track", "backend", "observation", "intended_for"}
        assert e["intended_for"] and e["observation"] in ("race39", "gate_frame", "deployable")
    from icarus import make_env
    from icarus.drone import PRESETS
    from icarus.policies.loader import load_policy

    for e in entries:  # each loads, on its own drone and observation, without a word
        track = "gen-seed1000000" if e["track"] == "generated" else e["track"]
        env = make_env("mujoco", track, observation=e["observation"],
                       drone=e["drone"] if e["drone"] in PRESETS else
                       "plugins/icarus-crazyflow/icarus_crazyflow/cf21B_500.toml")
        warnings: list[str] = []
        load_policy(e["name"], env, warn=warnings.append)
        assert warnings == [], warnings
