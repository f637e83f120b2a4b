"""`icarus probe` recovers a simulator's own reading of commands (signs, rate gains, hover
throttle) from its IMU alone, and a client set from what it wrote flies that simulator."""

from __future__ import annotations

import subprocess
import sys

import pytest
from bridge_peers import running_server

from icarus.bridge.probe import run_probe
from icarus.bridge.runner import fly
from icarus.config import read_config_tables
from icarus.drone import load_drone_file
from icarus.errors import IcarusUserError

#: Not the defaults: roll and yaw inverted, gains off 1, a curved throttle, no pose sent.
SIMULATOR = {"strict": True, "lockstep": True, "roll_sign": -1, "yaw_sign": -1,
             "rate_scale": (0.9, 1.1, 0.8), "hover_throttle": 0.42, "pose": False}


def test_the_probe_recovers_non_default_settings_and_its_files_fly(tmp_path):
    out = tmp_path / "probe.toml"
    with running_server(**SIMULATOR) as (_, where):
        report = run_probe(where["address"], "racer", {**where, "lockstep": True}, out,
                           say=lambda line: None)
    assert report["signs"] == [-1, 1, -1]
    assert report["rate_gains"] == pytest.approx([0.9, 1.1, 0.8], rel=0.08)
    assert report["hover_throttle"] == pytest.approx(0.42, abs=0.01)
    assert report["full_throttle_accel"] == pytest.approx(3.3 * 9.81, rel=0.02)  # racer
    env = read_config_tables(out)["env"]
    assert env["backend_options"]["roll_sign"] == -1 and env["backend_options"]["yaw_sign"] == -1
    assert env["backend_options"]["hover_throttle"] == pytest.approx(0.42, abs=0.01)
    drone = load_drone_file(tmp_path / env["drone"])
    assert drone.thrust_to_weight == pytest.approx(3.3, rel=0.02) and drone.name == "probed"
    # a client set from the probe's options completes a race on that simulator (with pose;
    # straight-3: the scripted pilot clips slalom-3's frames with the drone's body)
    with running_server(**{**SIMULATOR, "pose": True, "track": "straight-3"}) as (srv, where):
        flown = fly(where["address"], "scripted", "straight-3", episode_time=12.0,
                    drone=str(tmp_path / env["drone"]),
                    backend_options={**where, "lockstep": True, **env["backend_options"]},
                    say=lambda line: None)
    assert flown["completed"], flown


def test_without_the_probes_options_that_simulator_is_not_flown():
    with running_server(**{**SIMULATOR, "pose": True, "track": "straight-3"}) as (_, where):
        flown = fly(where["address"], "scripted", "straight-3", episode_time=6.0,
                    backend_options={**where, "lockstep": True}, say=lambda line: None)
    assert not flown["completed"], flown


def test_a_simulator_without_pose_is_one_line_for_a_pose_pilot():
    with running_server(**SIMULATOR) as (_, where), pytest.raises(
            IcarusUserError, match="streams no pose"):
        fly(where["address"], "scripted", "slalom-3", episode_time=3.0,
            backend_options={**where, "lockstep": True}, say=lambda line: None)


def test_probe_cli_refuses_an_option_it_measures():
    result = subprocess.run([sys.executable, "-m", "icarus.cli", "probe", "--connect",
                             "udp:127.0.0.1:9", "--backend-option", "roll_sign=-1"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "the probe measures it" in result.stderr
    assert "Traceback" not in result.stderr
