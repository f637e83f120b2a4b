"""Teacher-student distillation (DAgger, ``[train] method = "dagger"``): the teacher's view of
the true state, the student's observation history, a student that learns its teacher's
flying, resume, and one-line errors for bad recipes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

import icarus
from icarus.cli import app
from icarus.config import load_run_config
from icarus.errors import IcarusUserError
from icarus.files import write_toml
from policies.pilots import NumpyPilot, ObservationHistory


def _recipe(tmp_path, name="dagger.toml", env=None, train=None, distill=None):
    data = {
        "env": {**(env or {})},
        "train": {"method": "dagger", "track": "straight-3", "num_envs": 32,
                  "checkpoint_every": 4096, "eval_episodes": 0, "torch_threads": 1,
                  **(train or {})},
        "distill": {"teacher": "pretrained", "rollout_steps": 32, "updates": 40,
                    "batch_size": 512, **(distill or {})},
    }
    path = tmp_path / name
    path.write_text(write_toml(data))
    return path


def _train(*args):
    result = CliRunner().invoke(app, ["train", "--quiet", *map(str, args)])
    return result


def test_the_teachers_state_observation_is_the_race39_and_gate_frame_observation():
    kw = dict(num_envs=3, seed=1, imu_accel_noise=0.0, imu_gyro_noise=0.0)
    dep = icarus.make_env("mujoco", "circle-8", observation="deployable", **kw)
    race = icarus.make_env("mujoco", "circle-8", **kw)
    gate = icarus.make_env("mujoco", "circle-8", observation="gate_frame", **kw)
    for e in (dep, race, gate):
        e.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-0.3, 0.3, (3, 4)).astype(np.float32)
        a[:, 0] += 0.2
        obs_race, obs_gate = race.step(a)[0], gate.step(a)[0]
        dep.step(a)
        np.testing.assert_allclose(dep.state_observation("race39"), obs_race, atol=1e-5)
        np.testing.assert_allclose(dep.state_observation("gate_frame"), obs_gate, atol=1e-5)
        np.testing.assert_array_equal(dep.privileged_observation()[:, :39],
                                      dep.state_observation("gate_frame"))
    with pytest.raises(IcarusUserError, match="race39, gate_frame, gate_pose"):
        dep.state_observation("deployable")


def test_the_observation_history_stacks_newest_first_and_resets_rows():
    h = ObservationHistory(3)
    first = h(np.array([[1.0, 1.0], [5.0, 5.0]]))
    assert first.tolist() == [[1, 1, 0, 0, 0, 0], [5, 5, 0, 0, 0, 0]]
    h(np.array([[2.0, 2.0], [6.0, 6.0]]))
    h.reset(np.array([1]))
    third = h(np.array([[3.0, 3.0], [7.0, 7.0]]))
    assert third.tolist() == [[3, 3, 2, 2, 1, 1], [7, 7, 0, 0, 0, 0]]
    assert ObservationHistory(1)(np.ones((2, 2))).shape == (2, 2)
    strided = ObservationHistory(2, stride=2)
    seen = [strided(np.full((1, 1), float(k)))[0].tolist() for k in range(1, 5)]
    assert seen == [[1, 0], [2, 0], [3, 1], [4, 2]]


@pytest.mark.slow
def test_a_distilled_student_flies_its_teachers_course(tmp_path):
    """A race39 student of the shipped straight-3 pilot: the teacher's flying, learned by
    imitation in 30 k steps (the untrained network flies 0 %: see the last assert)."""
    config = _recipe(tmp_path, distill={"history": 2})
    out = tmp_path / "run"
    result = _train("--config", config, "--steps", 30_000, "--out", out)
    assert result.exit_code == 0, result.output
    pilot = NumpyPilot(out / "pilot.npz")
    assert pilot.meta["method"] == "dagger" and pilot.meta["teacher"] == "pretrained"
    assert pilot.meta["history"] == 2 and pilot.sizes() == (39, 4)
    from icarus.evaluation import evaluate

    def fly(path):
        results = evaluate(lambda n: icarus.make_env("mujoco", "straight-3", num_envs=n,
                                                     seed=7),
                           lambda env: NumpyPilot(path), episodes=16, seed=7)
        return np.mean([r.success for r in results])

    assert fly(out / "pilot.npz") >= 0.75
    rows = (out / "tb" / "progress.csv").read_text().splitlines()
    assert rows[0].count("distill/loss") == 1 and len(rows) > 5
    state = json.loads((out / "final" / "state.json").read_text())
    assert state["num_timesteps"] >= 30_000 and state["beta"] < 0.01
    assert sorted(p.name for p in (out / "checkpoints").iterdir())[-1].startswith("step_")
    # the same network untrained, in the same file format, does not fly the course
    import torch

    from icarus.training.distill import RunningStats, build_student, write_pilot

    torch.manual_seed(0)
    untrained = write_pilot(build_student(78, [256, 256], "tanh"), RunningStats(78, 10.0),
                            tmp_path / "untrained.npz", {"history": 2})
    assert fly(untrained) == 0.0


def test_each_episode_of_a_rollout_starts_with_an_empty_history(tmp_path, monkeypatch):
    """Short episodes (0.3 s) restart inside every rollout: the history a student reads at
    an episode's first step holds no observation of the episode before (zeros), and the
    next steps stack the new episode's observations only."""
    from icarus.training import distill as distill_module

    seen = []
    real_add = distill_module.Dataset.add

    def add(self, obs, act, first, h0):
        seen.append((obs.copy(), first.copy()))
        return real_add(self, obs, act, first, h0)

    monkeypatch.setattr(distill_module.Dataset, "add", add)
    config = _recipe(tmp_path, env={"episode_time": 0.3},
                     train={"num_envs": 8, "checkpoint_every": 100_000},
                     distill={"history": 3, "updates": 2})
    result = _train("--config", config, "--steps", 1024, "--out", tmp_path / "run")
    assert result.exit_code == 0, result.output
    obs = np.concatenate([o for o, _ in seen])  # (T, N, 3 D)
    first = np.concatenate([f for _, f in seen])  # (T, N)
    size = obs.shape[2] // 3
    restarts = first.copy()
    restarts[0] = False  # the run's start: zeros anyway
    assert restarts.sum() >= 8, "no episode restarted inside a rollout"
    np.testing.assert_array_equal(obs[first][:, size:], 0.0)
    t, n = np.nonzero(restarts[:-2])
    keep = ~first[t + 1, n]  # the episode's second step: this one's and the first's only
    np.testing.assert_array_equal(obs[t + 1, n][keep][:, size:2 * size], obs[t, n][keep][:, :size])
    np.testing.assert_array_equal(obs[t + 1, n][keep][:, 2 * size:], 0.0)


def test_a_resumed_distillation_continues_from_its_checkpoint(tmp_path):
    config = _recipe(tmp_path)
    out = tmp_path / "run"
    assert _train("--config", config, "--steps", 4096, "--out", out).exit_code == 0
    before = json.loads((out / "final" / "state.json").read_text())
    result = _train("--resume", out, "--steps", 8192)
    assert result.exit_code == 0, result.output
    after = json.loads((out / "final" / "state.json").read_text())
    assert before["num_timesteps"] == 4096 and after["num_timesteps"] == 8192
    assert after["iteration"] == before["iteration"] * 2
    assert after["beta"] == pytest.approx(before["beta"] * 0.5 ** before["iteration"])
    import csv

    with (out / "tb" / "progress.csv").open() as f:
        logged = [int(float(r["time/total_timesteps"])) for r in csv.DictReader(f)]
    assert logged == sorted(logged) and logged[-1] == 8192 and logged[0] == 1024


def test_bad_distillation_recipes_are_one_line_errors(tmp_path):
    bad = _recipe(tmp_path, "b.toml")
    bad.write_text(bad.read_text().replace('teacher = "pretrained"', ""))
    with pytest.raises(IcarusUserError, match="needs a teacher"):
        load_run_config(bad)
    with pytest.raises(IcarusUserError, match="critic"):
        load_run_config(_recipe(tmp_path, "c.toml", train={"critic": "privileged"}))
    with pytest.raises(IcarusUserError, match="action_bound_cost = 0.5 is a PPO"):
        load_run_config(_recipe(tmp_path, "e.toml", train={"action_bound_cost": 0.5}))
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-m", "icarus.cli", "train", "--quiet", "--steps", "1024", "--out",
         str(tmp_path / "d"), "--config",
         str(_recipe(tmp_path, "d.toml", distill={"teacher": "pretraind"}))],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert "pretraind" in proc.stderr and "did you mean 'pretrained'" in proc.stderr
    result = _train("--config", _recipe(tmp_path, "e.toml", distill={"teacher": "scripted"}),
                    "--steps", 1024, "--out", tmp_path / "e")
    assert isinstance(result.exception, IcarusUserError)
    assert "learned state-based pilot" in str(result.exception)
    deployable = tmp_path / "deployable.npz"
    from icarus.training.distill import RunningStats, build_student, write_pilot

    write_pilot(build_student(62, [8], "tanh"), RunningStats(62, 10.0), deployable,
                {"observation": "deployable"})
    result = _train("--config", _recipe(tmp_path, "f.toml", distill={"teacher": str(deployable)}),
                    "--steps", 1024, "--out", tmp_path / "f")
    assert isinstance(result.exception, IcarusUserError)
    assert "reads the 'deployable' observation" in str(result.exception)


def test_a_recurrent_students_pilot_file_flies_as_the_network_does(tmp_path):
    """The GRU student written as a pilot file: NumpyPilot gives the torch network's actions
    step after step, and reset() forgets an env's memory (its next action is the first
    step's again) while the other env keeps its own."""
    import torch

    from icarus.training.distill import RecurrentStudent, RunningStats, write_pilot

    torch.manual_seed(1)
    student = RecurrentStudent(6, [16, 8], "tanh", hidden=5)
    stats = RunningStats(6, 10.0)
    stats.update(np.random.default_rng(0).normal(1.0, 2.0, (100, 6)))
    path = write_pilot(student, stats, tmp_path / "gru.npz", {})
    pilot = NumpyPilot(path)
    assert pilot.meta["recurrent"] == {"cell": "gru", "hidden": 5, "after_layer": 0}
    obs = np.random.default_rng(2).normal(0.0, 1.0, (4, 2, 6)).astype(np.float32)
    h = torch.zeros(2, 5)
    pilot.reset()
    for k in range(4):
        with torch.no_grad():
            want, h = student.step(torch.as_tensor(stats(obs[k])), h)
        np.testing.assert_allclose(pilot(obs[k]), np.clip(want.numpy(), -1, 1), atol=1e-5)
    first = pilot.__class__(path)
    first_action = first(obs[0])
    pilot.reset(np.array([0]))
    again = pilot(obs[0])
    np.testing.assert_allclose(again[0], first_action[0], atol=1e-6)
    assert np.abs(again[1] - first_action[1]).max() > 1e-4  # env 1 remembers its flight


def test_a_deployable_student_records_its_camera_and_eval_flies_it_with_it(tmp_path):
    """A student of the deployable observation (the race39 teacher reads the true state):
    its pilot file records the observation and the camera (noise, dropouts) it trained
    with, and a pilot file's env table, which `icarus eval --policy` flies with, has both."""
    from icarus.policies.loader import run_env_table

    config = _recipe(tmp_path, env={"observation": "deployable",
                                    "camera": {"pixel_noise": 0.5, "dropout": 0.05}},
                     distill={"recurrent": 16})
    out = tmp_path / "run"
    assert _train("--config", config, "--steps", 2048, "--out", out).exit_code == 0
    pilot = NumpyPilot(out / "pilot.npz")
    assert pilot.sizes() == (62, 4) and pilot.meta["observation"] == "deployable"
    camera = pilot.meta["env_defaults"]["camera"]
    assert camera["pixel_noise"] == 0.5 and camera["dropout"] == 0.05
    env_table, source = run_env_table(str(out / "pilot.npz"))
    assert env_table["observation"] == "deployable" and env_table["camera"] == camera
    result = CliRunner().invoke(app, ["eval", "--policy", str(out / "pilot.npz"), "--track",
                                      "straight-3", "--episodes", "2", "--quiet"])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("name", ["straight-3-dagger", "circle-8-dagger", "split-s-dagger",
                                  "generated-dagger", "circle-8-ac", "circle-8-teacher",
                                  "split-s-teacher"])
def test_the_deployable_recipes_validate(name, monkeypatch):
    """configs/deployable/: the recipes of docs/results.md, "Pilots without pose"."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)
    config = load_run_config(root / "configs" / "deployable" / f"{name}.toml")
    if name.endswith("-dagger"):
        assert config.train.method == "dagger" and config.env.observation == "deployable"
        assert config.distill.history == 16 and config.distill.history_stride == 2
    elif name.endswith("-teacher"):
        assert config.env.reward.perception > 0 and config.env.observation == "race39"
    else:
        assert config.train.critic == "privileged"
