"""Training on generated tracks: the learning-progress level sampler, a tiny run with its
TensorBoard tags and resume, and the many-track evaluation of that run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tiny import tiny_config
from typer.testing import CliRunner

from icarus.cli import app
from icarus.curriculum.tracks import LearningProgressCallback
from icarus.files import read_toml


def test_learning_progress_prefers_the_level_whose_success_changes():
    """Level 0 is mastered, level 2 out of reach, level 1 improving: level 1 gets the most
    weight; every level keeps the exploration share."""
    lp = LearningProgressCallback(3)
    rng = np.random.default_rng(0)
    for t in range(600):
        lp.record(0, True)
        lp.record(2, False)
        lp.record(1, bool(rng.random() < t / 600))
    w = lp.update_weights()
    assert w[1] > 0.6 and w.argmax() == 1
    assert w.min() >= 0.2 / 3 - 1e-12 and abs(w.sum() - 1) < 1e-12
    fresh = LearningProgressCallback(3)
    fresh.load_state_dict(json.loads(json.dumps(lp.state_dict())))
    assert np.allclose(fresh.update_weights(), w)


def test_learning_progress_is_uniform_before_any_change():
    lp = LearningProgressCallback(4)
    assert np.allclose(lp.update_weights(), 0.25)
    for _ in range(50):
        lp.record(0, True)
    assert np.allclose(lp.update_weights(), 0.25)  # constant success: no progress anywhere


def _invoke(*args: str) -> str:
    result = CliRunner().invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def generated_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("gen")
    config = root / "tiny.toml"
    text = tiny_config(track="generated", eval_episodes=4)
    text += '\n[env]\n' if "[env]" not in text else ""
    config.write_text(text.replace("[env]\n", '[env]\nobservation = "gate_frame"\n', 1)
                      + '\n[tracks]\nseeds = [0, 300]\nlevels = 3\n'
                      'sampling = "learning_progress"\nreplay = 0.5\n')
    out = root / "run"
    _invoke("train", "--steps", "3000", "--out", str(out), "--config", str(config),
            "--seed", "1", "--quiet")
    return out


def test_a_generated_track_run_logs_levels_and_resumes(generated_run: Path) -> None:
    from test_training import _tags

    tags = _tags(generated_run / "tb")
    assert {f"tracks/level_mix/{k}" for k in range(3)} <= tags
    assert {f"tracks/success/{k}" for k in range(3)} <= tags
    saved = read_toml(generated_run / "config.toml", "run config")
    assert saved["tracks"]["seeds"] == [0, 300] and saved["env"]["observation"] == "gate_frame"
    state = json.loads(next((generated_run / "checkpoints").glob("step_*/state.json"))
                       .read_text())
    assert len(state["track_levels"]["weights"]) == 3
    assert {"tracks/replay_share", "tracks/replay_success", "tracks/replay_buffer"} <= tags
    assert state["track_replay"] and all(0 <= level < 3 and 0 <= seed < 300
                                         for level, seed in state["track_replay"])
    _invoke("train", "--resume", str(generated_run), "--steps", "4000", "--quiet")
    report = json.loads((generated_run / "eval.json").read_text())
    assert report["episodes"] == 4 and report["train_steps"] >= 4000


def test_many_track_eval_refuses_training_seeds_and_reports_features(generated_run, tmp_path):
    result = CliRunner().invoke(app, ["eval", "--policy", str(generated_run), "--tracks",
                                      "generated", "--count", "5", "--seed", "290", "--quiet"])
    assert result.exit_code != 0
    assert "overlap the training range 0..299" in str(result.exception) + result.output
    out = tmp_path / "many.json"
    _invoke("eval", "--policy", str(generated_run), "--tracks", "generated", "--count", "6",
            "--seed", "1000000", "--json", str(out), "--quiet")
    report = json.loads(out.read_text())
    assert report["episodes"] == 6 and report["tracks"]["seeds"] == [1_000_000, 1_000_006]
    assert report["tracks"]["training_seeds"] == [0, 300]
    assert set(report["track_analysis"]["features"]) >= {"max_turn_deg", "climb_m",
                                                         "max_lean_deg", "min_leg_m"}
    assert "run " in report["env_config"]  # flown with the run's env config (gate_frame)
    gates = report["gate_analysis"]
    # one attempt per gate passed, plus the gate each failed episode was lost at
    failed = 6 - round(report["metrics"]["success_rate_pct"] * 6 / 100)
    assert gates["attempts"] == round(report["metrics"]["avg_gates_passed"] * 6) + failed
    assert gates["losses"] == failed
    assert {"leg_m", "turn_in_deg", "size_m", "split_s"} <= set(gates["features"])
    rows = report["per_track"]
    assert rows["track"] == list(range(1_000_000, 1_000_006))
    assert sum(rows["success"]) == 6 - failed
    assert np.mean(rows["gates_passed"]) == pytest.approx(report["metrics"]["avg_gates_passed"])
    assert all(c == "none" for c, ok in zip(rows["crash_cause"], rows["success"], strict=True)
               if ok)
