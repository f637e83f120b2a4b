"""Drones as data: TOML files, the presets, `icarus drones`, and --drone everywhere."""

import json
import tomllib

import numpy as np
import pytest
from test_cli import icarus_cli as _cli
from typer.testing import CliRunner

import icarus
from icarus.cli import app
from icarus.config import load_run_config
from icarus.drone import AIGP, PRESETS, RACER, DroneParams, resolve_drone
from icarus.errors import IcarusUserError

runner = CliRunner()


def test_drones_lists_every_preset_with_its_source():
    result = runner.invoke(app, ["drones", "--json"])
    assert result.exit_code == 0
    listed = json.loads(result.stdout)
    assert set(listed) == {"racer", "crazyflie", "aigp"}
    for name, fields in listed.items():
        assert fields["source"], f"{name} documents no source"
    assert "ESTIMATE" in listed["aigp"]["description"]  # not an official figure


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_show_toml_and_json_load_back_unchanged(name, tmp_path):
    toml_text = runner.invoke(app, ["drones", "show", name, "--toml"]).stdout
    path = tmp_path / "drone.toml"
    path.write_text(toml_text)
    assert resolve_drone(str(path)) == PRESETS[name]
    json_text = runner.invoke(app, ["drones", "show", name, "--json"]).stdout
    assert DroneParams.model_validate(json.loads(json_text)) == PRESETS[name]


def test_awkward_strings_round_trip(tmp_path):
    drone = RACER.model_copy(update={"name": 'Bob\'s "quad" [v2]',
                                     "description": "line one\nline two \\ with a backslash"})
    path = tmp_path / "odd.toml"
    path.write_text(drone.to_toml())
    assert resolve_drone(str(path)) == drone


def test_existing_presets_have_every_effect_off():
    for drone in (PRESETS["racer"], PRESETS["crazyflie"]):
        assert drone.effects() == []
    assert set(AIGP.effects()) == {"drag", "motor lag", "idle thrust", "latency", "pid",
                                   "airmode"}
    assert AIGP.thrust_to_weight == pytest.approx(5.3)
    assert 0.045 <= AIGP.drag_quadratic[0] <= 0.05 and AIGP.arm_length == pytest.approx(0.14)
    assert (AIGP.command_latency, AIGP.thrust_delay) == (0.010, 0.015)


def test_a_bad_file_is_one_line_naming_file_field_value_and_fix(tmp_path):
    path = tmp_path / "mine.toml"
    text = RACER.to_toml().replace("thrust_to_weight = 3.3", "thrust_to_weight = 0.5")
    path.write_text(text)
    for args in (["drones", "show", str(path)], ["eval", "--drone", str(path), "--episodes", "1"],
                 ["check-backend", "mujoco", "--drone", str(path)],
                 ["train", "--drone", str(path), "--steps", "10", "--out", str(tmp_path / "r")]):
        proc = _cli(*args)
        assert proc.returncode == 2, (args, proc.stderr)
        line = proc.stderr.strip()
        assert "\n" not in line and "Traceback" not in line
        assert str(path) in line and "thrust_to_weight" in line and "0.5" in line
        assert "greater than 1" in line  # the fix: what the value must be
    assert not (tmp_path / "r").exists()  # nothing written for a bad drone


def test_unknown_keys_and_missing_files_are_user_errors(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(RACER.to_toml() + "drag_quadratik = [0.1, 0.1, 0.1]\n")
    with pytest.raises(IcarusUserError, match="drag_quadratik: unknown key"):
        resolve_drone(str(path))
    with pytest.raises(IcarusUserError, match="does not exist"):
        resolve_drone(str(tmp_path / "absent.toml"))
    with pytest.raises(IcarusUserError, match="did you mean 'racer'"):
        resolve_drone("racr")


def test_make_env_takes_a_name_a_path_or_params(tmp_path):
    path = tmp_path / "heavy.toml"
    heavy = RACER.model_copy(update={"name": "heavy", "mass": 1.7})
    path.write_text(heavy.to_toml())
    for spec in ("crazyflie", str(path), heavy):
        env = icarus.make_env("mujoco", "straight-3", drone=spec)
        expected = PRESETS["crazyflie"] if spec == "crazyflie" else heavy
        assert env.drone == expected
        assert env.physics.model.body_mass[1] == pytest.approx(expected.mass)  # the engine's body
        env.close()


def test_config_env_drone_file_and_the_saved_config_carries_it(tmp_path):
    drone_file = tmp_path / "fast.toml"
    fast = AIGP.model_copy(update={"name": "fast"})
    drone_file.write_text(fast.to_toml())
    config = tmp_path / "run.toml"
    config.write_text(f'[env]\ndrone = "{drone_file}"\n')
    run_config = load_run_config(config)
    assert run_config.env.drone == fast
    saved = tmp_path / "saved.toml"
    saved.write_text(run_config.to_toml())
    drone_file.unlink()  # the saved config needs the drone file no more
    again = load_run_config(saved)
    assert again.env.drone == fast
    assert tomllib.loads(saved.read_text())["env"]["drone"]["name"] == "fast"


def test_eval_and_train_fly_the_given_drone(tmp_path):
    drone_file = tmp_path / "cf.toml"
    drone_file.write_text(PRESETS["crazyflie"].model_copy(update={"name": "my-cf"}).to_toml())
    report = tmp_path / "eval.json"
    result = runner.invoke(app, ["eval", "--drone", str(drone_file), "--episodes", "2",
                                 "--json", str(report), "--quiet"])
    assert result.exit_code == 0, result.stdout
    assert json.loads(report.read_text())["drone"] == "my-cf"
    tiny = tmp_path / "tiny.toml"
    tiny.write_text("[env]\nepisode_time = 1.0\n[train]\nnum_envs = 8\nn_steps = 16\n"
                    "batch_size = 64\nn_epochs = 1\neval_episodes = 2\n")
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", "--config", str(tiny), "--drone", str(drone_file),
                                 "--steps", "128", "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.stdout
    saved = tomllib.loads((out / "config.toml").read_text())
    assert saved["env"]["drone"]["name"] == "my-cf"
    with np.load(out / "pilot.npz", allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
    assert meta["drone"] == "my-cf" and meta["drone_params"]["mass"] == pytest.approx(0.027)
    assert json.loads((out / "eval.json").read_text())["drone"] == "my-cf"


def test_check_backend_with_a_drone_file(tmp_path):
    path = tmp_path / "full.toml"
    path.write_text(AIGP.to_toml())
    result = runner.invoke(app, ["check-backend", "mujoco", "--drone", str(path),
                                 "--check", "free_fall", "--check", "rate_step"])
    assert result.exit_code == 0, result.stdout
    assert "with drone 'aigp'" in result.stdout and "reference" in result.stdout
