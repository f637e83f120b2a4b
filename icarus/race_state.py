"""``RaceState``: the race bookkeeping of every env in one place, and ``StepEvents``: what
one step found (arrays, env index first)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class RaceState:
    """Where each env's race stands; the env core reads and writes it, nothing else does."""

    steps: np.ndarray  # (N,) int: control steps into the episode
    course_index: np.ndarray  # (N,) int: gate passages so far (the target is this % gates)
    start_index: np.ndarray  # (N,) int: the passage index the episode started at
    potential: np.ndarray  # (N,) the progress potential toward the target gate
    gate_speed_sum: np.ndarray  # (N,) m/s summed over this episode's passages
    last_action: np.ndarray  # (N, 4) the action of the previous step
    track_id: np.ndarray  # (N,) int: the track's index in a list, or its generator seed
    track_level: np.ndarray  # (N,) int: the generator difficulty level (0: a fixed track)
    track_replay: np.ndarray  # (N,) bool: the track is a replay of a failed one

    @classmethod
    def zeros(cls, n: int) -> RaceState:
        return cls(steps=np.zeros(n, dtype=np.int64), course_index=np.zeros(n, dtype=np.int64),
                   start_index=np.zeros(n, dtype=np.int64), potential=np.zeros(n),
                   gate_speed_sum=np.zeros(n), last_action=np.zeros((n, 4)),
                   track_id=np.zeros(n, dtype=np.int64),
                   track_level=np.zeros(n, dtype=np.int64),
                   track_replay=np.zeros(n, dtype=bool))


@dataclass
class StepEvents:
    """What one step's race events were, per env (the stages of ``DroneRacingEnv.step``)."""

    target: np.ndarray  # (N,) int: the gate each env aimed at this step
    passed: np.ndarray  # (N,) bool: passed its target gate
    cause: np.ndarray  # (N,) int: the crash cause code (``race.CRASH_*``)
    crashed: np.ndarray  # (N,) bool
    completed: np.ndarray  # (N,) bool: the course is done
    truncated: np.ndarray  # (N,) bool: the time limit, without a crash or completion
    terminated: np.ndarray  # (N,) bool: crashed or completed
    done: np.ndarray  # (N,) bool: terminated or truncated
    success: np.ndarray  # (N,) bool: completed (hover: at the target at the time limit)
    potential_after: np.ndarray  # (N,) progress potential toward ``target`` after the step
    rpy: np.ndarray  # (N, 3) roll, pitch, yaw after the step
