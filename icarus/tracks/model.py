"""Tracks as data: gates of any orientation, start pose, arena, laps; TOML files.

A gate is a square opening in a frame. Its orientation is yaw, pitch and
roll (intrinsic Z-Y-X, the drones' convention): the rotated body x axis is
the passage direction (``normal``), y the opening's lateral axis, z its up
axis. Pitch and roll (the lean) are at most 30 degrees; a gate with both at
zero stands upright, as every gate did before leaning gates existed, so old
files load unchanged. The format is in docs/tracks.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Vec3 = tuple[float, float, float]

MAX_LEAN = math.radians(30.0)  # |pitch|, |roll| of a gate, rad


def _finite(value: float | tuple) -> float | tuple:
    values = value if isinstance(value, tuple) else (value,)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"must be finite, got {value}")
    return value


def gate_axes(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """(3, 3) rows: the gate's normal (passage direction), lateral and up axes, world frame.

    The columns of R = Rz(yaw) Ry(pitch) Rx(roll); positive pitch tips the passage
    direction down, positive roll turns the up axis towards -lateral (right-handed).
    """
    cy, sy = math.cos(yaw), math.sin(yaw)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cr, sr = math.cos(roll), math.sin(roll)
    rot = np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
    return rot.T


class Gate(BaseModel):
    """One gate: centre, orientation (yaw, optional pitch and roll), opening and frame."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position: Vec3 = Field(description="Centre of the opening, world frame, m.")
    yaw: float = Field(default=0.0, description="Heading of the passage direction, rad.")
    pitch: float = Field(
        default=0.0, ge=-MAX_LEAN, le=MAX_LEAN,
        description="Tilt of the passage direction, rad (positive: pointing down), |.| <= 30 deg.",
    )
    roll: float = Field(
        default=0.0, ge=-MAX_LEAN, le=MAX_LEAN,
        description="Lean of the frame about its passage direction, rad, |.| <= 30 deg.",
    )
    size: float = Field(default=1.0, gt=0, le=10, description="Inner opening, square side, m.")
    frame_width: float = Field(
        default=0.1, gt=0, le=2, description="Width of the frame band around the opening, m."
    )

    @field_validator("position", "yaw", "pitch", "roll")
    @classmethod
    def _finite_values(cls, value):
        return _finite(value)

    @property
    def outer_half(self) -> float:
        return self.size / 2 + self.frame_width

    @property
    def axes(self) -> np.ndarray:
        """(3, 3): normal, lateral, up (rows), world frame."""
        return gate_axes(self.yaw, self.pitch, self.roll)

    @property
    def normal(self) -> np.ndarray:
        return self.axes[0]

    def extent(self) -> np.ndarray:
        """(3,) half extent of the outer frame along world x, y, z (its corners' reach)."""
        return self.outer_half * (np.abs(self.axes[1]) + np.abs(self.axes[2]))

    def corners(self, half: float | None = None) -> np.ndarray:
        """(4, 3) corners of the square of half side ``half`` (default: the opening)."""
        h = self.size / 2 if half is None else half
        lat, up = self.axes[1], self.axes[2]
        signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
        return np.asarray(self.position) + h * (signs[:, :1] * lat + signs[:, 1:] * up)


class Track(BaseModel):
    """An ordered list of gates with a start pose, an arena and a lap count."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "custom"
    description: str = ""
    task: Literal["race", "hover"] = Field(
        default="race",
        description="'race': pass the gates in order. 'hover': reach and hold the single "
        "gate's centre; its frame is not an obstacle.",
    )
    gates: list[Gate] = Field(description="Gates in passage order.")
    start_position: Vec3 = (0.0, 0.0, 1.0)
    start_yaw: float = 0.0
    arena_min: Vec3 = (-10.0, -10.0, 0.0)
    arena_max: Vec3 = (10.0, 10.0, 6.0)
    laps: int = Field(default=1, ge=1, le=100)

    @field_validator("start_position", "start_yaw", "arena_min", "arena_max")
    @classmethod
    def _finite_values(cls, value):
        return _finite(value)

    @model_validator(mode="after")
    def _feasible(self) -> Track:
        if not self.gates:
            raise ValueError("gates: a track needs at least one gate; add a [[gates]] table")
        if self.task == "hover" and len(self.gates) != 1:
            raise ValueError("gates: a hover track has exactly one gate (the target point)")
        lo, hi = np.asarray(self.arena_min), np.asarray(self.arena_max)
        if not (hi > lo).all():
            raise ValueError("arena_max must exceed arena_min on every axis")
        if not (lo <= self.start_position).all() or not (self.start_position <= hi).all():
            raise ValueError(f"start_position {self.start_position} lies outside the arena")
        for i, gate in enumerate(self.gates):
            p, reach = np.asarray(gate.position), gate.extent()
            if p[2] - reach[2] <= 0.0:
                raise ValueError(
                    f"gates[{i}].position: the lowest corner of the frame is at z = "
                    f"{p[2] - reach[2]:.2f} m, below the ground; raise z above {reach[2]:.2f}"
                )
            if not ((p - reach >= lo).all() and (p + reach <= hi).all()):
                raise ValueError(
                    f"gates[{i}].position {gate.position}: the gate does not fit inside the "
                    f"arena {self.arena_min}..{self.arena_max}; move it or enlarge the arena"
                )
        centers = np.array([g.position for g in self.gates])
        outer = np.array([g.outer_half for g in self.gates])
        dist = np.linalg.norm(centers[:, None] - centers[None], axis=2)
        need = outer[:, None] + outer[None]
        close = np.argwhere(np.triu(dist < need, k=1))
        if close.size:
            i, j = (int(v) for v in close[0])
            raise ValueError(
                f"gates[{i}] and gates[{j}] overlap (centres {dist[i, j]:.2f} m apart, need "
                f"at least {need[i, j]:.2f} m); move one of them"
            )
        return self

    @property
    def num_gates(self) -> int:
        return len(self.gates)

    @property
    def course_length(self) -> int:
        """Gate passages in a complete course (gates x laps)."""
        return len(self.gates) * self.laps

    def transformed(self, translation: Vec3 = (0.0, 0.0, 0.0), yaw: float = 0.0,
                    name: str | None = None) -> Track:
        """The same course turned by ``yaw`` about the world z axis through the origin, then
        moved by ``translation``; the arena is the bounding box of the turned arena (moved
        up, it still reaches down to where it did: the ground does not move)."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        shift = np.asarray(translation, dtype=np.float64)

        def move(p) -> tuple[float, float, float]:
            return tuple(float(v) for v in rot @ np.asarray(p, dtype=np.float64) + shift)

        gates = [g.model_copy(update={"position": move(g.position), "yaw": g.yaw + yaw})
                 for g in self.gates]
        lo, hi = np.asarray(self.arena_min), np.asarray(self.arena_max)
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
        moved = box @ rot.T + shift
        low, high = moved.min(axis=0), moved.max(axis=0)
        # the ground stays where it is: a course moved up keeps the air below it
        low[2], high[2] = min(lo[2], low[2]), max(hi[2], high[2])
        return Track(
            name=name or f"{self.name}-moved", description=self.description, task=self.task,
            gates=gates, start_position=move(self.start_position),
            start_yaw=self.start_yaw + yaw, laps=self.laps,
            arena_min=tuple(float(v) for v in low), arena_max=tuple(float(v) for v in high),
        )

    def to_toml(self) -> str:
        """The track as TOML that ``load_track_file`` reads back (the one TOML writer)."""
        from ..files import write_toml

        data = self.model_dump(mode="json")
        data["gates"] = data.pop("gates")  # the [[gates]] array of tables after the scalars
        return write_toml(data)


def load_track_file(path: Path) -> Track:
    """Read and validate a TOML track; errors name the file, the field and the fix."""
    from ..files import load_toml_model

    return load_toml_model(path, Track, "track", "; see docs/tracks.md for the format")


def orient_gates(gates: list[dict], start: np.ndarray) -> list[Gate]:
    """Gates facing along the racing line from ``start``: yaw and pitch of the bisector of
    each gate's legs (a gate spec with a ``yaw`` keeps it; ``split`` marks a split-S gate
    whose outgoing leg is not a leg of the line)."""
    points = [start] + [g["position"] for g in gates]
    out = []
    for i, g in enumerate(gates):
        if g["yaw"] is not None:
            yaw, pitch = g["yaw"], 0.0
        else:
            inc = points[i + 1] - points[i]
            inc = inc / np.linalg.norm(inc)
            if i + 1 < len(gates) and gates[i + 1]["split"] is None:
                out_leg = points[i + 2] - points[i + 1]
                tangent = inc + out_leg / np.linalg.norm(out_leg)
            else:
                tangent = inc
            if np.linalg.norm(tangent) < 1e-6:  # a reversal: face the incoming leg
                tangent = inc
            tangent = tangent / np.linalg.norm(tangent)
            yaw = math.atan2(tangent[1], tangent[0])
            pitch = float(np.clip(-math.asin(np.clip(tangent[2], -1, 1)), -MAX_LEAN, MAX_LEAN))
        out.append(Gate(position=tuple(float(v) for v in g["position"]), yaw=yaw, pitch=pitch,
                        roll=g.get("roll", 0.0), size=g["size"], frame_width=g["frame"]))
    return out
