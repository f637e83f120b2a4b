"""Fuzz every registered backend with random, extreme and adversarial actions.

At least 100,000 env-steps in total: no exception, no non-finite observation
or reward, every episode that ends does so with a known cause and a clean
reset (the next observation is a start state), and every env-step belongs to
exactly one episode.
"""

import numpy as np
import pytest

import icarus
from icarus.observation import OBS_LAYOUT
from icarus.registry import backend_names

TOTAL_ENV_STEPS = 100_000
NUM_ENVS = 64


def _fuzzable() -> list[str]:
    """The backends fuzzed here: a backend that needs a peer to talk to (mavlink) is flown
    by its own tests against sim-server, so the budget is shared by the others."""
    from icarus.registry import get_backend

    return [b for b in backend_names() if not getattr(get_backend(b), "requires_simulator", None)]


def _steps_per_backend() -> int:
    return -(-TOTAL_ENV_STEPS // (len(_fuzzable()) * NUM_ENVS))  # control periods, rounded up


def test_the_fuzz_budget_adds_up_to_the_promised_total():
    assert len(_fuzzable()) >= 2
    assert len(_fuzzable()) * _steps_per_backend() * NUM_ENVS >= TOTAL_ENV_STEPS


def adversarial(step: int, rng: np.random.Generator, n: int) -> np.ndarray:
    """Cycle through the kinds of actions a broken or hostile policy produces."""
    kind = step % 5
    if kind == 0:  # uniform noise
        return rng.uniform(-1, 1, (n, 4))
    if kind == 1:  # bang-bang on every channel
        return rng.choice([-1.0, 1.0], (n, 4))
    if kind == 2:  # far out of range (clipped by the env)
        return rng.choice([-1e9, 1e9, 0.0], (n, 4))
    if kind == 3:  # full thrust and full rates on all axes: the fastest spin-up
        return np.ones((n, 4))
    # thrust off, alternate the rate sign every step: maximal torque reversals
    a = np.full((n, 4), -1.0)
    a[:, 1:] = (-1.0) ** (step // 5)
    return a


@pytest.mark.parametrize("backend", backend_names())
def test_fuzz_backend(backend, tmp_path, monkeypatch):
    from icarus.registry import get_backend

    if getattr(get_backend(backend), "requires_simulator", None):
        # a peer to talk to (mavlink): its own tests fly it against sim-server, and
        # check-backend's robustness check runs through it there
        pytest.skip(get_backend(backend).requires_simulator)
    monkeypatch.chdir(tmp_path)  # engines may log warnings (MUJOCO_LOG.TXT) into the cwd
    env = icarus.make_env(backend, "circle-8", num_envs=NUM_ENVS, seed=0,
                          random_start_gate=True, start_position_noise=0.5,
                          start_yaw_noise=3.0)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    steps = _steps_per_backend()
    position, clock = OBS_LAYOUT["position"], OBS_LAYOUT["time_fraction"].start
    low, high = np.array(env.track.arena_min), np.array(env.track.arena_max)
    radius = env.drone.collision_radius
    ended, steps_in_ended = 0, 0
    causes: set[str] = set()
    env_steps = 0  # counted as they run
    for step in range(steps):
        obs, reward, term, trunc, info = env.step(adversarial(step, rng, NUM_ENVS))
        env_steps += len(obs)
        assert np.isfinite(obs).all(), f"non-finite observation at step {step}"
        assert np.isfinite(reward).all(), f"non-finite reward at step {step}"
        for part in info["reward_components"].values():
            assert np.isfinite(part).all()
        done = term | trunc
        if done.any():
            ended += int(done.sum())
            steps_in_ended += int(np.round(info["episode_time"][done] * env.config.control_hz)
                                  .sum())
            final = info["final_obs"]
            assert np.isfinite(final[done]).all()
            assert (obs[done, clock] == 0.0).all()  # the next episode starts at time 0
            for i in np.flatnonzero(done):
                cause, where = info["crash_cause"][i], final[i, position].astype(float)
                causes.add(cause)
                if trunc[i]:  # the time limit: no crash, no success
                    assert cause == "none" and not info["success"][i]
                elif cause == "none":  # terminated without a crash: the course is complete
                    assert info["success"][i]
                elif cause == "ground":
                    assert where[2] <= radius + 1e-4, (where, radius)
                elif cause == "out_of_arena":
                    assert ((where < low + 1e-5) | (where > high - 1e-5)).any(), where
    # every env-step is in exactly one episode: the ended ones plus the ones still flying
    flying = int(np.round(obs[:, clock].astype(float) * env.max_steps).sum())
    assert steps_in_ended + flying == env_steps
    assert env_steps * len(_fuzzable()) >= TOTAL_ENV_STEPS  # this backend's share, run
    assert ended > 0 and "ground" in causes  # the cause checks above did run
