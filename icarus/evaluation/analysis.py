"""What failed episodes share: per-track and per-gate failure rates by feature quartile,
the paired per-track columns, and the time lost to an optimal lap."""

from __future__ import annotations

from typing import Any

import numpy as np

from .episodes import EpisodeResult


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
