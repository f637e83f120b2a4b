"""Tracks as batched arrays for the vectorized race logic: one row per env.

Every array has the env index first. Rows hold tracks of different gate
counts, padded to the largest (``max_gates``) with ``valid`` False; padded
gates have zero normals, so no segment ever crosses them, and the race
logic masks them besides. One track for every env is the batch whose rows
are all equal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IcarusUserError
from .model import Track


@dataclass
class TrackBatch:
    """N tracks as arrays (N envs, G = max gates)."""

    centers: np.ndarray  # (N, G, 3) m
    normals: np.ndarray  # (N, G, 3) passage directions, unit (zero where padded)
    laterals: np.ndarray  # (N, G, 3) the opening's lateral axis
    ups: np.ndarray  # (N, G, 3) the opening's up axis
    half_size: np.ndarray  # (N, G) half of the inner opening, m
    frame_width: np.ndarray  # (N, G) m
    valid: np.ndarray  # (N, G) bool: a real gate, not padding
    num_gates: np.ndarray  # (N,) int
    course_length: np.ndarray  # (N,) int: gate passages to complete the course
    arena_min: np.ndarray  # (N, 3)
    arena_max: np.ndarray  # (N, 3)
    start_position: np.ndarray  # (N, 3)
    start_yaw: np.ndarray  # (N,)
    hover: bool  # hover tracks (one target, no gates to pass); never mixed with race tracks

    @classmethod
    def allocate(cls, num_envs: int, max_gates: int, hover: bool = False) -> TrackBatch:
        n, g = num_envs, max(1, max_gates)
        return cls(
            centers=np.zeros((n, g, 3)), normals=np.zeros((n, g, 3)),
            laterals=np.zeros((n, g, 3)), ups=np.zeros((n, g, 3)),
            half_size=np.zeros((n, g)), frame_width=np.zeros((n, g)),
            valid=np.zeros((n, g), dtype=bool), num_gates=np.ones(n, dtype=np.int64),
            course_length=np.ones(n, dtype=np.int64), arena_min=np.zeros((n, 3)),
            arena_max=np.zeros((n, 3)), start_position=np.zeros((n, 3)),
            start_yaw=np.zeros(n), hover=hover,
        )

    @classmethod
    def from_tracks(cls, tracks: list[Track]) -> TrackBatch:
        """Row i is ``tracks[i]``."""
        batch = cls.allocate(len(tracks), max(t.num_gates for t in tracks),
                             hover=tracks[0].task == "hover")
        batch.set_rows(np.arange(len(tracks)), tracks)
        return batch

    @property
    def num_envs(self) -> int:
        return self.centers.shape[0]

    @property
    def max_gates(self) -> int:
        return self.centers.shape[1]

    def set_rows(self, ids: np.ndarray, tracks: list[Track]) -> None:
        """Row ``ids[k]`` becomes ``tracks[k]``; the padding grows if a track needs it."""
        for track in tracks:
            if (track.task == "hover") != self.hover:
                raise IcarusUserError(
                    f"track {track.name!r} is a {track.task} track but this env flies "
                    f"{'hover' if self.hover else 'race'} tracks; hover and race tracks cannot "
                    "share one env")
        needed = max((t.num_gates for t in tracks), default=0)
        if needed > self.max_gates:
            self._grow(needed)
        for i, track in zip(np.asarray(ids, dtype=np.int64), tracks, strict=True):
            g = track.num_gates
            axes = np.array([gate.axes for gate in track.gates])  # (g, 3, 3)
            for name, value in (("centers", [gate.position for gate in track.gates]),
                                ("normals", axes[:, 0]), ("laterals", axes[:, 1]),
                                ("ups", axes[:, 2]),
                                ("half_size", [gate.size / 2 for gate in track.gates]),
                                ("frame_width", [gate.frame_width for gate in track.gates])):
                row = getattr(self, name)[i]
                row[...] = 0.0
                row[:g] = value
            self.valid[i] = False
            self.valid[i, :g] = True
            self.num_gates[i] = g
            self.course_length[i] = track.course_length
            self.arena_min[i] = track.arena_min
            self.arena_max[i] = track.arena_max
            self.start_position[i] = track.start_position
            self.start_yaw[i] = track.start_yaw

    def _grow(self, max_gates: int) -> None:
        extra = max_gates - self.max_gates
        for name in ("centers", "normals", "laterals", "ups", "half_size", "frame_width",
                     "valid"):
            value = getattr(self, name)
            pad = [(0, 0), (0, extra)] + [(0, 0)] * (value.ndim - 2)
            setattr(self, name, np.pad(value, pad))

    def row(self, i: int) -> TrackBatch:
        """Row ``i`` as a batch of one (for the single-track view of one env)."""
        return TrackBatch(**{name: (getattr(self, name)[i:i + 1] if name != "hover"
                                    else self.hover) for name in self.__dataclass_fields__})
