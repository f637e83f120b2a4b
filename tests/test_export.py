"""Exported pilots: weights-only files that never unpickle, and ONNX equal to torch."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from icarus.cli import app
from icarus.errors import IcarusUserError

TINY = """
[env]
episode_time = 1.0

[train]
num_envs = 16
n_steps = 32
batch_size = 256
n_epochs = 2
checkpoint_every = 1024
eval_episodes = 0
"""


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
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    out = tmp_path / "pilot.onnx"
    _invoke("export", str(run), "--format", "onnx", "--out", str(out))
    model = PPO.load(str(run / "final" / "model.zip"), device="cpu")
    with (run / "final" / "vecnormalize.pkl").open("rb") as f:
        stats: VecNormalize = pickle.load(f)
    obs = np.random.default_rng(0).normal(0.0, 4.0, (4096, 39)).astype(np.float32)
    normalized = np.clip((obs - stats.obs_rms.mean) / np.sqrt(stats.obs_rms.var + stats.epsilon),
                         -stats.clip_obs, stats.clip_obs).astype(np.float32)
    with torch.no_grad():
        dist = model.policy.get_distribution(torch.from_numpy(normalized))
        expected = np.clip(dist.mode().numpy(), -1.0, 1.0)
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


