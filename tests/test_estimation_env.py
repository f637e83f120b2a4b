"""Flying on the estimate: ``[env] state_source = "estimate"`` in a real env (MuJoCo),
the observation it gives, the config's errors and ``metrics.estimator`` of a report."""

from __future__ import annotations

import numpy as np
import pytest

import icarus
from icarus.errors import IcarusUserError
from icarus.evaluation import evaluate, summarize
from icarus.observation import OBS_LAYOUT
from icarus.policies.loader import load_policy

CAMERA = {"pixel_noise": 1.0, "dropout": 0.05}


def _env(n=2, **overrides):
    return icarus.make_env("mujoco", "straight-3", num_envs=n, seed=0,
                           state_source="estimate", camera=CAMERA, **overrides)


def test_the_pilot_reads_the_estimate_close_to_the_truth():
    env = _env()
    pilot = load_policy("scripted", env, False, lambda m: None, False)
    obs, _ = env.reset(seed=0)
    position = OBS_LAYOUT["position"]
    gaps = []
    for _ in range(40):
        obs, *_ = env.step(pilot(obs))
        truth = env.state_observation("race39")
        np.testing.assert_allclose(obs[:, position], env.observer.filter.position(
            np.arange(2)), atol=1e-5)
        gaps.append(np.abs(obs[:, position] - truth[:, position]).max())
    env.close()
    # the estimate, not the truth (the start pose guess is off by the start noise) ...
    assert max(gaps) > 1e-3
    # ... and close to it once the gates are seen
    assert max(gaps[-10:]) < 0.1, gaps


def test_estimate_needs_a_state_observation():
    with pytest.raises(IcarusUserError, match="state_source = 'estimate'"):
        icarus.make_env("mujoco", "straight-3", state_source="estimate",
                        observation="deployable")
    with pytest.raises(IcarusUserError, match="state_source"):
        icarus.make_env("mujoco", "straight-3", state_source="estimated")


def test_a_report_on_the_estimate_carries_the_estimator_errors():
    results = evaluate(lambda n: _env(n, episode_time=2.0),
                       lambda env: load_policy("scripted", env, False, lambda m: None, False),
                       episodes=2, seed=0)
    report = summarize(results, {})
    est = report["metrics"]["estimator"]
    for key in ("position_rms_m", "position_p95_m", "velocity_rms_mps", "attitude_rms_deg",
                "gate_in_view_share"):
        assert np.isfinite(est[key]), key
    assert 0.0 < est["position_rms_m"] < 0.2
    assert est["gate_in_view_share"] > 0.5  # straight ahead: the gates are in view
    assert est["steps"] == sum(int(round(r.episode_time * 50)) + 1 for r in results)
    truth = summarize(evaluate(lambda n: icarus.make_env("mujoco", "straight-3", num_envs=n,
                                                         seed=0, episode_time=2.0),
                               lambda env: load_policy("scripted", env, False,
                                                       lambda m: None, False),
                               episodes=1, seed=0), {})
    assert "estimator" not in truth["metrics"]


def test_the_pilots_listing_says_what_each_pilot_reads():
    import json

    from typer.testing import CliRunner

    from icarus.cli import app

    got = CliRunner().invoke(app, ["pilots", "--json"])
    assert got.exit_code == 0, got.output
    entries = json.loads(got.output)
    assert entries and all(e["state_source"] in ("truth", "estimate") for e in entries)
    assert all(e["observation"] for e in entries)
    by_name = {e["name"]: e for e in entries}
    assert by_name["grandprix-17-racer"]["state_source"] == "truth"
