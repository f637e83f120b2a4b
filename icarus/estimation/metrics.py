"""The estimator's errors against the truth as an evaluation reports them
(``metrics.estimator``): RMS and 95th percentile over every control step of every
episode, and the share of steps whose latest camera frame had a usable gate."""

from __future__ import annotations

import math

import numpy as np


def estimator_metrics(episodes: list[dict[str, np.ndarray]]) -> dict[str, float | int]:
    """``episodes``: ``EstimatingObserver.episode_errors`` dicts (errors (T, 3), in_view
    (T,)). Position in m, velocity in m/s, attitude in degrees."""
    errors = np.concatenate([e["errors"] for e in episodes]) if episodes else np.zeros((0, 3))
    in_view = np.concatenate([e["in_view"] for e in episodes]) if episodes else np.zeros(0)
    if errors.shape[0] == 0:
        return {"steps": 0}
    err = errors.astype(np.float64)

    def rms(col: int) -> float:
        return float(math.sqrt(np.mean(err[:, col] ** 2)))

    return {
        "position_rms_m": rms(0),
        "position_p95_m": float(np.percentile(err[:, 0], 95)),
        "position_max_m": float(err[:, 0].max()),
        "velocity_rms_mps": rms(1),
        "velocity_p95_mps": float(np.percentile(err[:, 1], 95)),
        "attitude_rms_deg": math.degrees(rms(2)),
        "attitude_p95_deg": math.degrees(float(np.percentile(err[:, 2], 95))),
        "gate_in_view_share": float(np.mean(in_view)),
        "steps": int(err.shape[0]),
        "episodes": len(episodes),
    }
