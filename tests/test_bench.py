"""`icarus bench` runs and writes JSON of the documented shape (no speed floor here)."""

import json

from typer.testing import CliRunner


def test_bench_writes_valid_json(tmp_path):
    from icarus.cli import app

    out, png = tmp_path / "bench.json", tmp_path / "scaling.png"
    result = CliRunner().invoke(app, [
        "bench", "--backend", "mujoco", "--num-envs", "1", "--num-envs", "4", "--no-sb3",
        "--no-learner", "--repeats", "1", "--min-time", "0.01", "--json", str(out),
        "--plot", str(png)])
    assert result.exit_code == 0, result.stdout
    report = json.loads(out.read_text())
    assert {"cpu", "cores", "python"} <= set(report["machine"])
    # measurements only: figures of other projects live in docs/results.md
    assert set(report) == {"machine", "drone", "results", "drone_cost", "peak_memory_mb",
                           "command", "commit", "clean"}
    assert "gym-pybullet-drones" not in result.stdout
    rows = report["results"]
    assert len(rows) == 2 * 2 * 2  # num_envs x modes x rate settings
    for row in rows:
        assert set(row) == {"backend", "num_envs", "mode", "physics_hz", "control_hz",
                            "env_steps_per_s"}
        assert row["mode"] in ("batched", "per_env") and row["env_steps_per_s"] > 0
    assert {(r["physics_hz"], r["control_hz"]) for r in rows} == {(500, 50), (240, 30)}
    assert png.stat().st_size > 10_000
    cost = report["drone_cost"]  # the full drone model against the ideal one, side by side
    assert cost["num_envs"] == 256 and cost["drone"] == "aigp"
    assert cost["cost_ratio"] == cost["ideal_env_steps_per_s"] / cost["full_env_steps_per_s"]


def test_bench_flies_the_given_drone(tmp_path):
    from icarus.cli import app

    out = tmp_path / "bench.json"
    result = CliRunner().invoke(app, [
        "bench", "--backend", "pybullet", "--num-envs", "1", "--no-sb3", "--no-learner",
        "--no-drone-cost",
        "--drone", "crazyflie", "--repeats", "1", "--min-time", "0.01", "--json", str(out)])
    assert result.exit_code == 0, result.stdout
    report = json.loads(out.read_text())
    assert report["drone"] == "crazyflie" and "drone_cost" not in report


def test_bench_sb3_part_shape():
    from icarus.bench import NullVecEnv

    env = NullVecEnv(8)
    obs = env.reset()
    assert obs.shape == (8, 39)
    env.step_async(None)
    assert env.step_wait()[0].shape == (8, 39)


def test_every_recorded_result_names_its_command_and_commit():
    """docs/results.md quotes benchmarks/results/*.json: each says how to reproduce it, the
    commit (a bare hash: no '+dirty') and whether the code matched it (``clean``)."""
    import re
    from pathlib import Path

    results = sorted((Path(__file__).parents[1] / "benchmarks" / "results").glob("*.json"))
    assert results
    for path in results:
        data = json.loads(path.read_text())
        assert data.get("command", "").startswith(("icarus ", "python benchmarks/")), path.name
        assert re.fullmatch(r"[0-9a-f]{7,40}", data.get("commit", "")), path.name
        assert isinstance(data.get("clean"), bool), path.name


def test_provenance_names_the_command_and_the_code():
    from icarus.bench import provenance

    record = provenance("python benchmarks/learning.py hover --seed 0")
    assert record["command"] == "python benchmarks/learning.py hover --seed 0"
    assert record["commit"] != "" and "+" not in record["commit"]
    assert isinstance(record["clean"], bool)


def test_provenance_marks_uncommitted_code(tmp_path, capsys):
    """A tree with an edited tracked file gives clean=false (and a warning); committed, true."""
    import subprocess

    from icarus.bench import provenance

    repo = tmp_path / "repo"
    (repo / "icarus").mkdir(parents=True)
    (repo / "icarus" / "code.py").write_text("x = 1\n")

    def git(*args):
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo,
                       check=True, capture_output=True)

    git("init", "-q")
    git("add", ".")
    git("commit", "-q", "-m", "init")
    assert provenance("icarus x", root=str(repo))["clean"] is True
    (repo / "icarus" / "code.py").write_text("x = 2\n")
    record = provenance("icarus x", root=str(repo))
    assert record["clean"] is False and "+" not in record["commit"]
    assert "clean=false" in capsys.readouterr().err


def test_a_per_env_loop_is_timed_on_what_its_build_budget_allowed():
    from icarus.bench import bench_stepping

    built: dict[str, int] = {}
    rate = bench_stepping("mujoco", 16, "per_env", 500, 50, min_time=0.01, repeats=1,
                          build_budget_s=0.0, built=built)
    assert built == {"instances": 1} and rate > 0
    built = {}
    bench_stepping("mujoco", 2, "per_env", 500, 50, min_time=0.01, repeats=1, built=built)
    assert built == {}  # within the budget: every instance, nothing recorded


def test_the_default_bench_measures_the_built_in_engines_only(tmp_path, monkeypatch):
    """A plugin (crazyflow, installed by make setup) is measured only when named."""
    import icarus.bench as bench
    from icarus.cli import app

    measured: list[str] = []

    def fake_stepping(backend, *args, **kwargs):
        measured.append(backend)
        return 1.0

    monkeypatch.setattr(bench, "bench_stepping", fake_stepping)
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(app, ["bench", "--num-envs", "1", "--no-sb3", "--no-learner",
                                      "--no-drone-cost", "--json", str(out)])
    assert result.exit_code == 0, result.stdout
    assert set(measured) == {"mujoco", "pybullet"}
