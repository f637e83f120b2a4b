"""Reports say where their episodes started, and time laps from the track's start unless
asked: a run trained from random start gates is evaluated from the start, by `icarus train`
and by `icarus eval RUN`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tiny import tiny_config
from typer.testing import CliRunner

from icarus.cli import app
from icarus.files import write_toml


@pytest.fixture(scope="module")
def random_gate_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("start")
    config = root / "tiny.toml"
    text = tiny_config(eval_episodes=4)
    config.write_text(text.replace("[env]\n", "[env]\nrandom_start_gate = true\n", 1))
    out = root / "run"
    result = CliRunner().invoke(app, ["train", "--config", str(config), "--steps", "512",
                                      "--out", str(out), "--track", "straight-5"])
    assert result.exit_code == 0, result.output
    assert "random_start_gate = true" in (out / "config.toml").read_text()
    return out


def test_the_closing_report_of_train_flies_from_the_start_and_says_so(random_gate_run):
    report = json.loads((random_gate_run / "eval.json").read_text())
    assert report["start"] == "track start"


def test_eval_of_a_run_flies_from_the_start_unless_asked(random_gate_run, tmp_path):
    runner = CliRunner()
    default, asked = tmp_path / "default.json", tmp_path / "asked.json"
    result = runner.invoke(app, ["eval", "--policy", str(random_gate_run), "--episodes", "4",
                                 "--json", str(default)])
    assert result.exit_code == 0, result.output
    assert "track start" in result.output  # the printed table names the start mode
    assert json.loads(default.read_text())["start"] == "track start"
    result = runner.invoke(app, ["eval", "--policy", str(random_gate_run), "--episodes", "4",
                                 "--random-start-gate", "--json", str(asked), "--quiet"])
    assert result.exit_code == 0, result.output
    assert json.loads(asked.read_text())["start"] == "random start gate"
    # a --config that asks for random start gates is asking too
    config = tmp_path / "random.toml"
    config.write_text(write_toml({"env": {"random_start_gate": True}}))
    result = runner.invoke(app, ["eval", "--policy", str(random_gate_run), "--episodes", "4",
                                 "--config", str(config), "--json", str(asked), "--quiet"])
    assert result.exit_code == 0, result.output
    assert json.loads(asked.read_text())["start"] == "random start gate"
