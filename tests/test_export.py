"""Exported pilots: weights-only files that never unpickle, and ONNX equal to torch."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from tiny import tiny_config
from typer.testing import CliRunner

from icarus.cli import app
from icarus.errors import IcarusUserError

TINY = tiny_config()


def _user_error(*args: str) -> str:
    """The message of the IcarusUserError a command raises (the CLI prints it, exit 2)."""
    result = CliRunner().invoke(app, list(args))
    assert isinstance(result.exception, IcarusUserError), result.output
    return str(result.exception)


def _invoke(*args: str):
    result = CliRunner().invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("export")
    (root / "tiny.toml").write_text(TINY)
    out = root / "run"
    _invoke("train", "--steps", "1024", "--out", str(out), "--config", str(root / "tiny.toml"),
            "--seed", "1", "--quiet")
    return out


def test_weights_export_records_the_interface_and_loads_without_pickle(run, tmp_path,
                                                                       monkeypatch):
    out = tmp_path / "pilot.npz"
    _invoke("export", str(run), "--format", "weights", "--out", str(out))
    with np.load(out, allow_pickle=False) as data:  # raises if anything is pickled
        meta = json.loads(str(data["meta"]))
    assert meta["obs_dim"] == 39 and meta["action_dim"] == 4 and meta["drone"] == "racer"
    assert meta["obs_layout"]["gate0_rel_position"] == [18, 21]
    assert "body_rates" in meta["action_mapping"]

    def refuse(*args, **kwargs):
        raise AssertionError("a weights-only pilot must load without unpickling")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    report = tmp_path / "eval.json"
    _invoke("eval", "--policy", str(out), "--episodes", "2", "--json", str(report), "--quiet")
    assert json.loads(report.read_text())["episodes"] == 2


def test_onnx_matches_the_torch_policy(run, tmp_path):
    import onnxruntime
    from stable_baselines3.common.vec_env import VecNormalize

    from icarus.policies.learners import load_model

    out = tmp_path / "pilot.onnx"
    _invoke("export", str(run), "--format", "onnx", "--out", str(out))
    model = load_model(run / "final" / "model.zip")
    with (run / "final" / "vecnormalize.pkl").open("rb") as f:
        stats: VecNormalize = pickle.load(f)
    obs = np.random.default_rng(0).normal(0.0, 4.0, (4096, 39)).astype(np.float32)
    normalized = np.clip((obs - stats.obs_rms.mean) / np.sqrt(stats.obs_rms.var + stats.epsilon),
                         -stats.clip_obs, stats.clip_obs).astype(np.float32)
    expected = np.clip(model.predict(normalized, deterministic=True)[0], -1.0, 1.0)
    session = onnxruntime.InferenceSession(str(out))
    got = session.run(["action"], {"obs": obs})[0]
    assert got.shape == (4096, 4)
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_pickle_based_policies_need_the_explicit_flag(run, tmp_path):
    model = run / "final" / "model.zip"
    message = _user_error("eval", "--policy", str(model), "--episodes", "1")
    assert "--allow-pickle" in message and "run" in message
    _invoke("eval", "--policy", str(model), "--episodes", "1", "--allow-pickle", "--quiet")


def test_policy_with_the_wrong_observation_size_names_both_sizes(tmp_path):
    bad = tmp_path / "bad.npz"
    meta = {"layers": 1, "activation": "tanh", "obs_dim": 12, "action_dim": 4}
    np.savez(bad, meta=np.array(json.dumps(meta)), w0=np.zeros((4, 12), np.float32),
             b0=np.zeros(4, np.float32))
    message = _user_error("eval", "--policy", str(bad), "--episodes", "1")
    assert "12" in message and "39" in message


@pytest.mark.parametrize("content", [b"", b"not a zip at all"])
def test_broken_pilot_files_are_one_line_errors(tmp_path, content):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(content)
    assert str(bad) in _user_error("eval", "--policy", str(bad), "--episodes", "1")


def test_export_of_a_directory_without_a_model(tmp_path):
    assert "holds no model" in _user_error("export", str(tmp_path), "--out",
                                           str(tmp_path / "x.npz"))




def test_missing_observation_statistics_are_refused_by_name(run, tmp_path):
    """A run that normalized observations exports and flies only with its statistics."""
    import shutil

    broken = tmp_path / "run"
    shutil.copytree(run, broken)
    for stats in broken.rglob("vecnormalize.pkl"):
        stats.unlink()
    message = _user_error("export", str(broken / "final" / "model.zip"))
    assert "vecnormalize.pkl" in message and "normalize_obs" in message
    message = _user_error("eval", "--policy", str(broken / "final" / "model.zip"),
                          "--allow-pickle", "--episodes", "1")
    assert "vecnormalize.pkl" in message
    # a weights file that lost its statistics says so too
    with np.load(run / "pilot.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files if k not in ("obs_mean", "obs_var")}
    stripped = tmp_path / "stripped.npz"
    np.savez(stripped, **arrays)
    assert "observation statistics" in _user_error("eval", "--policy", str(stripped),
                                                   "--episodes", "1")


def test_a_pilot_flown_on_another_drone_or_rate_is_named(run):
    result = CliRunner().invoke(app, ["eval", "--policy", str(run / "pilot.npz"), "--drone",
                                      "crazyflie", "--episodes", "1", "--quiet"])
    assert result.exit_code == 0
    assert "drone 'racer' vs 'crazyflie'" in result.output and "mass" in result.output
    message = _user_error("eval", "--policy", str(run / "pilot.npz"), "--config",
                          str(run / "config.toml"), "--episodes", "1", "--strict",
                          "--drone", "crazyflie")
    assert "another world" in message
    from icarus import make_env
    from icarus.policies.loader import load_policy, pilot_differences

    env = make_env("mujoco", "straight-3", control_hz=100, physics_hz=500)
    seen: list[str] = []
    load_policy(str(run / "pilot.npz"), env, warn=seen.append)
    assert seen and "control rate 50 Hz vs 100 Hz" in seen[0]
    same = make_env("mujoco", "straight-3")
    assert pilot_differences({"drone": "racer", "control_hz": 50}, same) == []
    moved = {"obs_layout": {"position": [3, 6], "velocity": [0, 3]}}
    assert "observation layout differs" in pilot_differences(moved, same)[0]


def test_eval_of_a_run_flies_the_runs_env_config(run, tmp_path):
    """The tiny run trained with 1 s episodes: eval flies 1 s episodes unless told."""
    report = tmp_path / "eval.json"
    _invoke("eval", "--policy", str(run), "--episodes", "2", "--json", str(report), "--quiet")
    data = json.loads(report.read_text())
    assert data["episode_time"] == 1.0 and str(run / "config.toml") in data["env_config"]
    _invoke("eval", "--policy", str(run), "--episodes", "2", "--json", str(report), "--quiet",
            "--episode-time", "3")
    data = json.loads(report.read_text())
    assert data["episode_time"] == 3.0 and "--episode-time" in data["env_config"]
    _invoke("eval", "--policy", "scripted", "--episodes", "1", "--json", str(report), "--quiet")
    assert json.loads(report.read_text())["env_config"] == "defaults"
