"""`icarus pilots`: each shipped pilot's episode time and its recorded success on its own
course, read from the pilot files and the committed record (benchmarks/results/pilots.json),
never typed in."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from icarus.cli import app
from icarus.env import EnvConfig
from icarus.policies.catalog import PILOT_RECORDS, pilot_catalog
from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta


def _record(success: float, gates: float = 50.0) -> dict:
    return {"success_rate_pct": success, "gates_completed_pct": gates, "crash_rate_pct": 10.0,
            "avg_lap_time": 3.5, "episodes": 7, "course": "circle-8", "backend": "mujoco",
            "start": "track start", "episode_time_s": 8.0, "command": "icarus eval ..."}


def test_the_catalog_reads_each_pilots_figures_from_the_record_file(tmp_path):
    records = tmp_path / "pilots.json"
    records.write_text(json.dumps({"commit": "abc1234", "clean": True, "pilots": {
        "circle-8-racer": _record(71.0), "circle-8-deployable": _record(0.0, 12.5)}}))
    entries = {e["name"]: e for e in pilot_catalog(records)}
    assert set(entries) == set(SHIPPED_PILOTS)
    racer, deployable = entries["circle-8-racer"], entries["circle-8-deployable"]
    assert racer["record"]["success_rate_pct"] == 71.0 and racer["finishes_a_lap"] is True
    assert racer["record"]["commit"] == "abc1234" and racer["record"]["episodes"] == 7
    assert deployable["finishes_a_lap"] is False
    assert deployable["record"]["gates_completed_pct"] == 12.5
    assert entries["generalist"]["record"] is None
    assert entries["generalist"]["finishes_a_lap"] is None
    # the episode time is the pilot file's, or the env default where it records none
    assert entries["generalist"]["episode_time_s"] == 60.0
    assert entries["generalist"]["episode_time_from"] == "pilot file"
    assert "episode_time" not in pilot_file_meta("pretrained").get("env_defaults", {})
    assert entries["pretrained"]["episode_time_s"] == EnvConfig().episode_time
    assert entries["pretrained"]["episode_time_from"] == "env default"
    assert all(e["record"] is None for e in pilot_catalog(tmp_path / "missing.json"))


def test_every_shipped_pilot_has_a_record_flown_with_its_own_episode_time():
    data = json.loads(PILOT_RECORDS.read_text())
    assert {"commit", "clean", "command"} <= set(data)
    for entry in pilot_catalog():
        record = entry["record"]
        assert record is not None, f"{entry['name']}: no record in {PILOT_RECORDS}"
        assert record["episodes"] >= 100 and record["start"] == "track start"
        assert record["episode_time_s"] == entry["episode_time_s"], entry["name"]
        if entry["track"] != "generated":
            assert record["course"] == entry["track"], entry["name"]
        assert record["backend"] == entry["intended_for"][0], entry["name"]


def test_icarus_pilots_shows_episode_time_and_recorded_success():
    runner = CliRunner()
    result = runner.invoke(app, ["pilots", "--json"])
    assert result.exit_code == 0, result.output
    entries = {e["name"]: e for e in json.loads(result.output)}
    expected = {e["name"]: e for e in pilot_catalog()}
    assert entries == json.loads(json.dumps(expected))
    result = CliRunner(env={"COLUMNS": "400"}).invoke(app, ["pilots"])
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    for name, e in expected.items():
        row = next(line for line in lines if f" {name} " in line)
        assert f"{e['episode_time_s']:g} s" in row
        assert f"{e['record']['success_rate_pct']:.0f} % of {e['record']['episodes']}" in row
        assert ("does not finish a lap" in row) == (not e["finishes_a_lap"]), row
