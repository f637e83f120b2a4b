"""Episodes that start on a lap (``[env] start_trajectory``): the lap's state, the gates it
has passed, the share, and clear errors for a lap that does not belong to the track."""

from __future__ import annotations

import numpy as np
import pytest

from icarus import make_env
from icarus.control import command_to_action
from icarus.errors import IcarusUserError
from icarus.optimal import OptimalResult, plan


@pytest.fixture(scope="module")
def lap(tmp_path_factory):
    path = tmp_path_factory.mktemp("lap") / "straight-3.npz"
    plan("straight-3", "racer", nodes=16).save(path)
    return path


def _env(lap, share=1.0, **kw):
    return make_env("mujoco", kw.pop("track", "straight-3"), num_envs=kw.pop("num_envs", 64),
                    seed=kw.pop("seed", 3), start_trajectory=str(lap),
                    start_trajectory_share=share, start_position_noise=0.0, **kw)


def test_episodes_start_on_the_lap_with_its_state_and_the_gates_it_passed(lap):
    best = OptimalResult.load(lap)
    env = _env(lap)
    env.reset(seed=3)
    state = env.physics_state()
    times = np.linspace(0.0, best.gate_times[-1], 4001)
    pos, vel, quat, rates = best.state_at(times)
    k = np.argmin(np.linalg.norm(state.position[:, None] - pos[None], axis=2), axis=1)
    assert np.abs(state.position - pos[k]).max() < 0.02
    assert np.abs(state.velocity - vel[k]).max() < 0.2
    assert np.abs(np.abs(np.sum(state.quaternion * quat[k], axis=1)) - 1).max() < 1e-3
    passed = np.searchsorted(np.asarray(best.gate_times), times[k], side="right")
    assert (env.race.course_index == passed).all()
    assert len(set(passed.tolist())) == 3  # starts before each of the three gates
    assert np.linalg.norm(state.velocity, axis=1).max() > 10  # at speed, not from rest


def test_a_start_on_the_lap_flies_on_with_the_lap_commands(lap):
    """The state is the lap's: its commands, from the drawn time on, finish the course."""
    best = plan("straight-3", "racer", nodes=20, gate_margin=0.3)
    path = lap.with_name("fine.npz")
    best.save(path)
    env = _env(path, num_envs=1, seed=5, control_hz=500, physics_hz=2000, start_yaw_noise=0.0)
    env.reset(seed=5)
    times = np.linspace(0.0, best.gate_times[-1], 20001)
    pos = best.state_at(times)[0]
    t0 = times[np.argmin(np.linalg.norm(pos - env.physics_state().position[0], axis=1))]
    assert t0 > 0.1  # started along the lap, not at its start
    dt = 1.0 / 500
    for k in range(int((best.lap_time - t0) / dt) + 10):
        t = np.array([min(t0 + (k + 0.5) * dt, best.t[-1] - 1e-9)])
        action = command_to_action(best.command_at(t, env.drone.rate_gain), env.drone)
        _, _, term, trunc, info = env.step(action.astype(np.float32))
        if term[0] or trunc[0]:
            break
    assert bool(info["success"][0]), info["crash_cause"][0]


def test_the_share_and_no_lap_leave_the_usual_starts(lap):
    plain = make_env("mujoco", "straight-3", num_envs=64, seed=3, start_position_noise=0.0)
    none = _env(lap, share=0.0)
    obs_plain, _ = plain.reset(seed=3)
    obs_none, _ = none.reset(seed=3)
    assert np.linalg.norm(none.physics_state().velocity, axis=1).max() == 0.0
    half = _env(lap, share=0.5, num_envs=400)
    half.reset(seed=3)
    moving = np.linalg.norm(half.physics_state().velocity, axis=1) > 0
    assert 0.4 < moving.mean() < 0.6
    assert obs_plain.shape == obs_none.shape


@pytest.mark.parametrize("track, expected", [
    ("circle-8", "passes 3 gates"),
    ("straight-4", "passes 3 gates"),
    ("slalom-3", "from gate"),
    (["straight-3", "straight-3"], "a track per env"),
])
def test_a_lap_of_another_track_is_refused_with_the_fix(lap, track, expected):
    with pytest.raises(IcarusUserError, match=expected) as err:
        _env(lap, track=track)
    assert "start_trajectory" in str(err.value)


def test_a_missing_or_foreign_file_is_refused(tmp_path):
    with pytest.raises(IcarusUserError, match="does not exist; write one with"):
        _env(tmp_path / "nope.npz")
    junk = tmp_path / "junk.npz"
    np.savez(junk, x=np.zeros(3))
    with pytest.raises(IcarusUserError, match="not an `icarus optimal --out` file"):
        _env(junk)
