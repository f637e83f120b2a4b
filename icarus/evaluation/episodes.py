"""Episode metrics and the evaluation report.

``evaluate`` flies each episode on its own drone of one batched env (so a
crash that ends early cannot bias the sample towards short episodes) and
collects one ``EpisodeResult`` per episode. ``summarize`` turns them into
the report users already know (``metrics.success_rate_pct`` ...).
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..env import DroneRacingEnv

Policy = Callable[[np.ndarray], np.ndarray]

# Drones flown at once; more episodes run in several rounds.
MAX_BATCH = 256


@dataclass
class EpisodeResult:
    """What one episode did."""

    gates_passed: int
    gates_to_pass: int
    success: bool
    crash_cause: str  # "none" when it did not crash
    lap_time: float | None  # s, when the course was completed
    episode_time: float  # s
    speed_at_gates: list[float]  # m/s at each passage
    reward: float
    start_gate: int
    path: list[list[float]] = field(default_factory=list)  # positions, when recorded
    gate_times: list[float] = field(default_factory=list)  # s into the episode, per passage
    track_id: int = 0  # the track's index in a list, or its generator seed
    track_level: int = 0  # the generator difficulty level (0 for a fixed track)
    #: On the estimate (``[env] state_source = "estimate"``): the estimator's errors at each
    #: step (``EstimatingObserver.episode_errors``), for ``metrics.estimator``; not written.
    estimator: dict[str, np.ndarray] | None = field(default=None, repr=False)


def evaluate(
    env_factory: Callable[[int], DroneRacingEnv],
    policy_factory: Callable[[DroneRacingEnv], Any],
    episodes: int,
    seed: int = 0,
    record_paths: bool = False,
    progress: Callable[[int], None] | None = None,
    tracks: list | None = None,
    max_batch: int = MAX_BATCH,
) -> list[EpisodeResult]:
    """Run ``episodes`` episodes; ``env_factory(n)`` makes an env of ``n`` drones, at most
    ``max_batch`` (a simulator that flies one drone: 1, rounds one after another).

    ``tracks``: one track per episode (episode k flies ``tracks[k]``; ``track_id`` is then
    k), for evaluations over many tracks; otherwise the env's own track source decides."""
    if tracks is not None and len(tracks) < episodes:
        raise ValueError(f"{episodes} episodes need as many tracks, got {len(tracks)}")
    results: list[EpisodeResult] = []
    round_index = 0
    while len(results) < episodes:
        start = len(results)
        n = min(max_batch, episodes - start)
        env = env_factory(n)
        try:
            if tracks is not None:
                env.set_track(list(tracks[start:start + n]))
            policy = policy_factory(env)
            got = _run_round(env, policy, seed + 7919 * round_index, record_paths, progress)
            if tracks is not None:
                for r in got:
                    r.track_id += start
            results += got
        finally:
            env.close()
        round_index += 1
    return results


def _run_round(
    env: DroneRacingEnv,
    policy: Any,
    seed: int,
    record_paths: bool,
    progress: Callable[[int], None] | None,
) -> list[EpisodeResult]:
    n = env.num_envs
    obs, _ = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(np.arange(n))
    active = np.ones(n, dtype=bool)
    reward_sum = np.zeros(n)
    speeds: list[list[float]] = [[] for _ in range(n)]
    times: list[list[float]] = [[] for _ in range(n)]
    paths: list[list[list[float]]] = [[] for _ in range(n)]
    out: list[EpisodeResult | None] = [None] * n
    course_length = env.track_batch.course_length.copy()  # each env's first (only) episode
    hover = env.track_batch.hover
    if record_paths:  # positions from the env's state: every observation layout has a path
        start = env.positions
        for i in range(n):
            paths[i].append(start[i].astype(float).tolist())
    speed_sum = np.zeros(n)
    while active.any():
        actions = policy(obs)
        obs, reward, terminated, truncated, info = env.step(actions)
        reward_sum += np.where(active, reward, 0.0)
        done = (terminated | truncated) & active
        passed = info["passed_gate"] & active
        # the speed at a passage: the env's own sum of speeds at gates, which grows by it
        speed = info["speed_at_gates_sum"] - speed_sum
        speed_sum = info["speed_at_gates_sum"]
        for i in np.flatnonzero(passed):
            speeds[i].append(float(speed[i]))
            times[i].append(float(info["episode_time"][i]))
        if record_paths:
            for i in np.flatnonzero(active):
                paths[i].append(info["position"][i].astype(float).tolist())
        for i in np.flatnonzero(done):
            lap = float(info["lap_time"][i])
            out[i] = EpisodeResult(
                # a hover episode has one "gate": the target, reached when it succeeds
                gates_passed=int(info["success"][i]) if hover else int(info["gates_passed"][i]),
                gates_to_pass=int(course_length[i] - info["start_gate"][i]),
                success=bool(info["success"][i]),
                crash_cause=str(info["crash_cause"][i]),
                lap_time=None if math.isnan(lap) else lap,
                episode_time=float(info["episode_time"][i]),
                speed_at_gates=speeds[i],
                reward=float(reward_sum[i]),
                start_gate=int(info["start_gate"][i]),
                path=paths[i],
                gate_times=times[i],
                track_id=int(info["track_id"][i]) if "track_id" in info else 0,
                track_level=int(info["track_level"][i]) if "track_level" in info else 0,
            )
            if hasattr(env.observer, "episode_errors"):  # flying on the estimate
                out[i].estimator = env.observer.episode_errors(i)
            if progress is not None:
                progress(1)
        active &= ~done
    return [r for r in out if r is not None]


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


#: What a report's ``start`` key says: where each episode began.
START_MODES = {False: "track start", True: "random start gate"}


def start_mode(env_config: Any) -> str:
    """``track start`` (laps timed from the track's start pose, the default of every
    report) or ``random start gate`` (each episode starts just past a random gate, a
    training aid that a report flies only when asked)."""
    return START_MODES[bool(env_config.random_start_gate)]


def summarize(results: list[EpisodeResult], meta: dict[str, Any]) -> dict[str, Any]:
    """The evaluation report: episodes, metrics, per-gate reach, and the run's settings."""
    n = len(results)
    laps = [r.lap_time for r in results if r.lap_time is not None]
    speeds = [s for r in results for s in r.speed_at_gates]
    to_pass = max((r.gates_to_pass for r in results), default=0)
    reach = [
        100.0 * sum(r.gates_passed > k for r in results) / n if n else 0.0
        for k in range(to_pass)
    ]
    completed = [min(1.0, r.gates_passed / r.gates_to_pass) for r in results if r.gates_to_pass]
    crashes = Counter(r.crash_cause for r in results if r.crash_cause != "none")
    return {
        "episodes": n,
        "metrics": {
            "gates_completed_pct": 100.0 * float(np.mean(completed)) if completed else 0.0,
            "success_rate_pct": 100.0 * sum(r.success for r in results) / n if n else 0.0,
            "crash_rate_pct": 100.0 * sum(crashes.values()) / n if n else 0.0,
            "avg_lap_time": _mean(laps),
            "best_lap_time": min(laps) if laps else None,
            "avg_speed_at_gates": _mean(speeds),
            "avg_gates_passed": _mean([r.gates_passed for r in results]),
            "avg_episode_reward": _mean([r.reward for r in results]),
            "gate_reach_pct": reach,
            "crash_causes": dict(crashes),
            **_estimator_metrics(results),
        },
        **meta,
    }


def _estimator_metrics(results: list[EpisodeResult]) -> dict[str, Any]:
    """``{"estimator": ...}`` when the episodes flew on the estimate, else nothing."""
    got = [r.estimator for r in results if r.estimator is not None]
    if not got:
        return {}
    from ..estimation.metrics import estimator_metrics

    return {"estimator": estimator_metrics(got)}


def write_report(report: dict[str, Any], path: Path, results: list[EpisodeResult] | None = None,
                 include_episodes: bool = False) -> None:
    """Write the report as JSON (atomically: a temporary file, then a rename)."""
    data = dict(report)
    if include_episodes and results is not None:
        data["episode_results"] = [{k: v for k, v in asdict(r).items() if k != "estimator"}
                                   for r in results]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def fmt(value: Any, spec: str = ".2f", unit: str = "") -> str:
    """A report value for a table or a title: '-' for None, ``spec`` for floats."""
    if value is None:
        return "-"
    return f"{value:{spec}}{unit}" if isinstance(value, float) else f"{value}{unit}"
