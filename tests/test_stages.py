"""A run keeps each stage's config (stages/NN-config.toml), and its pilot file lists the
stages with what each changed, from the run directory."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tiny import tiny_config
from typer.testing import CliRunner

from icarus.cli import app
from icarus.config import RunConfig, load_run_config
from icarus.training.stages import record_stage, stage_index, stage_summary
from policies.pilots import NumpyPilot


def _config(**train) -> RunConfig:
    return RunConfig.model_validate({"train": train})


def test_a_stage_is_recorded_when_the_merged_config_changes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    record_stage(out, _config(steps=1000, learning_rate=1e-3), 0)
    record_stage(out, _config(steps=1000, learning_rate=1e-3), 600)  # a plain resume
    record_stage(out, _config(steps=5000, learning_rate=1e-4), 1000)
    rows = stage_index(out)
    assert [(r["stage"], r["from_step"]) for r in rows] == [(1, 0), (2, 1000)]
    assert load_run_config(out / "stages" / "01-config.toml").train.learning_rate == 1e-3
    assert load_run_config(out / "stages" / "02-config.toml").train.learning_rate == 1e-4
    assert load_run_config(out / "config.toml").train.steps == 5000
    first, second = stage_summary(out)
    assert first["changes"] == {"train.steps": 1000, "train.learning_rate": 1e-3}
    assert first["to_step"] == 1000 and second["to_step"] is None
    assert second["changes"] == {"train.steps": 5000, "train.learning_rate": 1e-4}
    assert second["config"] == "stages/02-config.toml"


def test_a_run_from_before_stages_keeps_its_old_config_as_the_first_stage(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.toml").write_text(_config(steps=1000).to_toml())
    record_stage(out, _config(steps=2000), 1000)
    first, second = stage_summary(out)
    assert first["from_step"] is None and first["changes"] == {"train.steps": 1000}
    assert second["from_step"] == 1000 and second["changes"] == {"train.steps": 2000}


@pytest.mark.slow
def test_a_resumed_run_with_a_new_config_lists_both_stages_in_its_pilot(tmp_path):
    config = tmp_path / "tiny.toml"
    config.write_text(tiny_config())
    out = tmp_path / "run"
    runner = CliRunner()
    result = runner.invoke(app, ["train", "--config", str(config), "--steps", "512", "--out",
                                 str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    stage2 = tmp_path / "stage2.toml"
    stage2.write_text("[train]\nlearning_rate = 0.0001\n")
    result = runner.invoke(app, ["train", "--resume", str(out), "--config", str(stage2),
                                 "--steps", "1024", "--quiet"])
    assert result.exit_code == 0, result.output
    stages = NumpyPilot(out / "pilot.npz").meta["stages"]
    assert [s["stage"] for s in stages] == [1, 2]
    assert stages[0]["from_step"] == 0 and stages[1]["from_step"] == 512
    assert stages[0]["changes"]["train.steps"] == 512
    assert stages[0]["changes"]["env.episode_time"] == 1.0
    assert stages[1]["changes"] == {"train.steps": 1024, "train.learning_rate": 0.0001}
    assert json.loads((out / "stages" / "stages.json").read_text())[1]["from_step"] == 512
    from icarus.policies.export import export_weights

    exported = NumpyPilot(export_weights(out, tmp_path / "export.npz")).meta
    assert exported["stages"] == stages
