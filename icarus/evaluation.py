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

from .env import DroneRacingEnv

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
            if progress is not None:
                progress(1)
        active &= ~done
    return [r for r in out if r is not None]


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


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
        },
        **meta,
    }


def write_report(report: dict[str, Any], path: Path, results: list[EpisodeResult] | None = None,
                 include_episodes: bool = False) -> None:
    """Write the report as JSON (atomically: a temporary file, then a rename)."""
    data = dict(report)
    if include_episodes and results is not None:
        data["episode_results"] = [asdict(r) for r in results]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    tmp.replace(path)


def fmt(value: Any, spec: str = ".2f", unit: str = "") -> str:
    """A report value for a table or a title: '-' for None, ``spec`` for floats."""
    if value is None:
        return "-"
    return f"{value:{spec}}{unit}" if isinstance(value, float) else f"{value}{unit}"


def _by_quartile(features: list[dict[str, float]], outcome: np.ndarray) -> dict[str, Any]:
    """For each feature of ``features`` (one dict per item, ``outcome[i]`` True where it
    went well): means
    over failed and over ok items, the failure rate (%) in each quartile of the feature and
    its ``spread`` (highest quartile rate minus lowest, points), ranked by spread. A
    feature of at most 4 distinct values (a flag, a split-S count) is grouped by value
    instead (``values`` in place of ``quartile_edges``; rates in that order). NaN values
    (the feature does not apply, like the turn out of a course's last gate) are left out."""
    out: dict[str, Any] = {}
    for key in features[0]:
        values = np.array([f[key] for f in features], dtype=np.float64)
        known = ~np.isnan(values)  # NaN: the feature does not apply to that item
        values, ok = values[known], outcome[known]
        if values.size == 0:
            continue
        distinct = np.unique(values)
        row: dict[str, Any] = {
            "failed_mean": float(values[~ok].mean()) if (~ok).any() else None,
            "completed_mean": float(values[ok].mean()) if ok.any() else None,
        }
        if distinct.size <= 4:
            # a flag or a small count (split-S): quartiles would tie; one group per value
            bins = np.searchsorted(distinct, values)
            row["values"] = distinct.tolist()
        else:
            edges = np.quantile(values, [0.0, 0.25, 0.5, 0.75, 1.0])
            bins = np.clip(np.searchsorted(edges[1:-1], values, side="right"), 0, 3)
            row["quartile_edges"] = edges.tolist()
        rates = [100.0 * float((~ok[bins == b]).mean()) if (bins == b).any() else None
                 for b in range(4)]
        present = [r for r in rates if r is not None]
        row["failure_pct_by_quartile"] = rates
        row["spread"] = (max(present) - min(present)) if present else 0.0
        out[key] = row
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["spread"]))


def gate_analysis(results: list[EpisodeResult], gate_features: list[list[dict[str, float]]]
                  ) -> dict[str, Any]:
    """Where along a course the failures happen, gate by gate (one episode per track).

    ``gate_features[k]`` holds one dict per gate of ``results[k]``'s track, in course order
    (``tracks.generator.gate_features``). Every gate an episode flew towards is an attempt:
    the ones it passed, and the one it was heading for when it crashed or ran out of time
    (a loss there). A long course fails more often than a short one only because it has
    more gates; per attempt, a gate's own features show which gates a pilot loses. Returns
    the attempts, the losses, the loss rate per attempt (%) and, per feature, the loss rate
    in each quartile of that feature over all attempts (``_by_quartile``)."""
    rows: list[dict[str, float]] = []
    lost: list[bool] = []
    for r, gates in zip(results, gate_features, strict=True):
        if not gates:
            continue
        reached = min(r.gates_passed + (0 if r.success else 1), r.gates_to_pass)
        for j in range(reached):
            rows.append(gates[(r.start_gate + j) % len(gates)])
            lost.append(not r.success and j == reached - 1)
    if not rows:
        return {"attempts": 0, "losses": 0, "loss_pct": None, "features": {}}
    lost_arr = np.array(lost)
    return {"attempts": len(rows), "losses": int(lost_arr.sum()),
            "loss_pct": 100.0 * float(lost_arr.mean()),
            "features": _by_quartile(rows, ~lost_arr)}


def per_track(results: list[EpisodeResult], ids: list[int]) -> dict[str, list]:
    """Each track's outcome, as columns (one entry per track, in evaluation order):
    ``track`` (its id, the generator seed), ``success``, ``gates_passed``, ``gates_to_pass``
    and ``crash_cause``. Two evaluations of the same tracks and seed pair up row by row
    (``benchmarks/compare_evals.py``): a paired difference is far less noisy than two
    success rates."""
    return {"track": [int(i) for i in ids],
            "success": [bool(r.success) for r in results],
            "gates_passed": [int(r.gates_passed) for r in results],
            "gates_to_pass": [int(r.gates_to_pass) for r in results],
            "crash_cause": [str(r.crash_cause) for r in results]}


def track_analysis(results: list[EpisodeResult], features: list[dict[str, float]],
                   ids: list[int], worst: int = 10) -> dict[str, Any]:
    """What the failed tracks share, for an evaluation over many tracks (one episode each).

    ``features[k]`` describes the track of ``results[k]`` (``tracks.generator.
    track_features``), ``ids[k]`` names it (its generator seed). For each feature: its mean
    over failed and over completed tracks, and the failure rate in each quartile of the
    feature (``spread``: highest quartile rate minus lowest, in points; the list is sorted
    by it, so the features failures share come first). ``worst``: the tracks with the
    smallest share of gates passed."""
    ok = np.array([r.success for r in results])
    ranked = _by_quartile(features, ok)
    order = sorted(range(len(results)), key=lambda k: (
        results[k].success, results[k].gates_passed / max(1, results[k].gates_to_pass)))
    worst_tracks = [{"track": ids[k], "gates_passed": results[k].gates_passed,
                     "gates_to_pass": results[k].gates_to_pass,
                     "crash_cause": results[k].crash_cause} for k in order[:worst]
                    if not results[k].success]
    return {"features": ranked, "worst": worst_tracks}


def optimal_comparison(results: list[EpisodeResult], optimal: dict[str, Any]) -> dict[str, Any]:
    """Time lost per segment against an optimal lap (``icarus optimal --json`` figures):
    the mean duration of each segment (start -> gate 0, gate 0 -> gate 1 ...) over the
    episodes that flew the whole course from the start, minus the optimal one."""
    best = np.asarray(optimal["segment_times"], dtype=np.float64)
    whole = [r for r in results if r.success and r.start_gate == 0
             and len(r.gate_times) == len(best)]
    out: dict[str, Any] = {"optimal_lap_time": float(best.sum()), "episodes": len(whole),
                           "optimal_segment_times": best.tolist()}
    if not whole:
        out.update(pilot_segment_times=None, time_lost=None, lap_ratio=None)
        return out
    flown = np.mean([np.diff([0.0, *r.gate_times]) for r in whole], axis=0)
    out.update(pilot_segment_times=flown.tolist(), time_lost=(flown - best).tolist(),
               lap_ratio=float(flown.sum() / best.sum()))
    return out
