"""The link's figures: what a MAVLink session counted (latency, IMU intervals, deadline
misses, contacts) and their report form in ms."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LinkStats:
    """What the link measured (local clock, s, unless noted)."""

    deadline_misses: int = 0
    steps: int = 0
    latency: list[float] = field(default_factory=list)  # telemetry used -> command at the peer
    compute: list[float] = field(default_factory=list)  # observation delivered -> command sent
    round_trip: list[float] = field(default_factory=list)  # TIMESYNC
    imu_intervals: list[float] = field(default_factory=list)  # by time_usec
    imu_arrival_intervals: list[float] = field(default_factory=list)
    collisions: int = 0  # COLLISION samples
    contact_episodes: int = 0  # runs of samples (a new one after 0.1 s without)
    heartbeats: int = 0
    bad_packets: int = 0
    nonfinite: int = 0  # telemetry messages dropped for NaN or inf fields


def percentile_ms(values: list[float], q: float) -> float | None:
    """The ``q``-th percentile of ``values`` (s) in ms, None when empty."""
    return None if not values else float(np.percentile(np.asarray(values) * 1e3, q))


def link_figures(stats: LinkStats) -> dict:
    """The link's figures for a report (ms; None where nothing was measured)."""
    intervals = stats.imu_intervals

    def spread(values):
        return {"p50": percentile_ms(values, 50), "p99": percentile_ms(values, 99),
                "max": percentile_ms(values, 100)}

    return {
        "deadline_misses": stats.deadline_misses,
        "steps": stats.steps,
        "latency_ms": spread(stats.latency),
        "compute_ms": spread(stats.compute),
        "round_trip_ms": spread(stats.round_trip),
        "imu": {
            "rate_hz": (None if not intervals else float(1.0 / np.mean(intervals))),
            "interval_ms": spread(intervals),
            "interval_std_ms": (None if not intervals else float(np.std(intervals) * 1e3)),
            "arrival_jitter_ms": (None if len(stats.imu_arrival_intervals) < 2 else float(
                np.std(np.subtract(stats.imu_arrival_intervals, intervals[-len(
                    stats.imu_arrival_intervals):])) * 1e3)),
        },
        "collision_samples": stats.collisions,
        "contact_episodes": stats.contact_episodes,
        "heartbeats": stats.heartbeats,
        "bad_packets": stats.bad_packets,
        "nonfinite_telemetry": stats.nonfinite,
    }
