"""Tracks as data: gates, start pose, arena, laps; built-ins and TOML files.

A gate is a square opening in a vertical frame. Its passage direction is its
normal ``(cos yaw, sin yaw, 0)``. Built-in tracks are addressed by name
(``straight-3``, ``circle-8``, ``random-6-seed2`` ...); any other name is read
as a path to a TOML file (format in docs/tracks.md).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .errors import IcarusUserError

Vec3 = tuple[float, float, float]


def _finite(value: float | tuple) -> float | tuple:
    values = value if isinstance(value, tuple) else (value,)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"must be finite, got {value}")
    return value


class Gate(BaseModel):
    """One gate: centre, heading of its passage direction, opening and frame."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    position: Vec3 = Field(description="Centre of the opening, world frame, m.")
    yaw: float = Field(default=0.0, description="Passage direction (cos yaw, sin yaw, 0), rad.")
    size: float = Field(default=1.0, gt=0, le=10, description="Inner opening, square side, m.")
    frame_width: float = Field(
        default=0.1, gt=0, le=2, description="Width of the frame band around the opening, m."
    )

    @field_validator("position", "yaw")
    @classmethod
    def _finite_values(cls, value):
        return _finite(value)

    @property
    def outer_half(self) -> float:
        return self.size / 2 + self.frame_width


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
            p = np.asarray(gate.position)
            if p[2] - gate.outer_half <= 0.0:
                raise ValueError(
                    f"gates[{i}].position: bottom of the frame is at z = "
                    f"{p[2] - gate.outer_half:.2f} m, below the ground; raise z above "
                    f"{gate.outer_half:.2f}"
                )
            if not ((p - gate.outer_half >= lo).all() and (p + gate.outer_half <= hi).all()):
                raise ValueError(
                    f"gates[{i}].position {gate.position}: the gate does not fit inside the "
                    f"arena {self.arena_min}..{self.arena_max}; move it or enlarge the arena"
                )
        for i in range(len(self.gates)):
            for j in range(i + 1, len(self.gates)):
                a, b = self.gates[i], self.gates[j]
                dist = float(np.linalg.norm(np.subtract(a.position, b.position)))
                if dist < a.outer_half + b.outer_half:
                    raise ValueError(
                        f"gates[{i}] and gates[{j}] overlap (centres {dist:.2f} m apart, need "
                        f"at least {a.outer_half + b.outer_half:.2f} m); move one of them"
                    )
        return self

    @property
    def num_gates(self) -> int:
        return len(self.gates)

    @property
    def course_length(self) -> int:
        """Gate passages in a complete course (gates x laps)."""
        return len(self.gates) * self.laps

    def arrays(self) -> TrackArrays:
        return TrackArrays.from_track(self)

    def to_toml(self) -> str:
        """The track as TOML that ``load_track_file`` reads back (the one TOML writer)."""
        from .files import write_toml

        data = self.model_dump(mode="json")
        data["gates"] = data.pop("gates")  # the [[gates]] array of tables after the scalars
        return write_toml(data)


@dataclass(frozen=True)
class TrackArrays:
    """A track as arrays for the vectorized race logic (G gates)."""

    centers: np.ndarray  # (G, 3) m
    normals: np.ndarray  # (G, 3) passage directions, unit
    laterals: np.ndarray  # (G, 3) in-plane horizontal axis (normal rotated +90 deg about z)
    half_size: np.ndarray  # (G,) half of the inner opening, m
    frame_width: np.ndarray  # (G,) m
    arena_min: np.ndarray  # (3,)
    arena_max: np.ndarray  # (3,)
    course_length: int  # gate passages to complete the course
    hover: bool

    @classmethod
    def from_track(cls, track: Track) -> TrackArrays:
        yaw = np.array([g.yaw for g in track.gates])
        zeros = np.zeros_like(yaw)
        return cls(
            centers=np.array([g.position for g in track.gates], dtype=np.float64),
            normals=np.stack([np.cos(yaw), np.sin(yaw), zeros], axis=1),
            laterals=np.stack([-np.sin(yaw), np.cos(yaw), zeros], axis=1),
            half_size=np.array([g.size / 2 for g in track.gates]),
            frame_width=np.array([g.frame_width for g in track.gates]),
            arena_min=np.asarray(track.arena_min, dtype=np.float64),
            arena_max=np.asarray(track.arena_max, dtype=np.float64),
            course_length=track.course_length,
            hover=track.task == "hover",
        )

    @property
    def num_gates(self) -> int:
        return self.centers.shape[0]


# --- built-in tracks ---------------------------------------------------------------

GATE_SPACING = 5.0  # m between successive gates on generated tracks
RACE_ALTITUDE = 1.5  # m


def racing_line_yaws(start: tuple[float, float], points: list[tuple[float, float]]) -> list[float]:
    """Yaw of each gate along the bisector of its incoming and outgoing legs (xy).

    The last gate faces along its incoming leg. Gates set this way are crossed
    square-on by a drone that flies the polyline start -> gate 0 -> gate 1 ...
    """
    xy = np.array([start, *points], dtype=np.float64)
    legs = np.diff(xy, axis=0)
    legs /= np.maximum(np.linalg.norm(legs, axis=1, keepdims=True), 1e-9)
    yaws = []
    for i in range(len(points)):
        direction = legs[i] + (legs[i + 1] if i + 1 < len(legs) else 0.0)
        yaws.append(float(math.atan2(direction[1], direction[0])))
    return yaws


def straight(n: int) -> Track:
    """``n`` gates in a line along +x, 5 m apart."""
    gates = [Gate(position=(GATE_SPACING * (i + 1), 0.0, RACE_ALTITUDE)) for i in range(n)]
    return Track(
        name=f"straight-{n}",
        description=f"{n} gates in a straight line, {GATE_SPACING:g} m apart",
        gates=gates,
        start_position=(0.0, 0.0, RACE_ALTITUDE),
        arena_min=(-3.0, -5.0, 0.0),
        arena_max=(GATE_SPACING * n + 5.0, 5.0, 5.0),
    )


def slalom(n: int) -> Track:
    """``n`` gates along +x, alternating 1.5 m left and right, angled to the line."""
    xy = [(GATE_SPACING * (i + 1), 1.5 * (-1) ** i) for i in range(n)]
    gates = [
        Gate(position=(x, y, RACE_ALTITUDE), yaw=yaw)
        for (x, y), yaw in zip(xy, racing_line_yaws((0.0, 0.0), xy), strict=True)
    ]
    return Track(
        name=f"slalom-{n}",
        description=f"{n} gates along x alternating +-1.5 m in y",
        gates=gates,
        start_position=(0.0, 0.0, RACE_ALTITUDE),
        arena_min=(-3.0, -6.0, 0.0),
        arena_max=(GATE_SPACING * n + 5.0, 6.0, 5.0),
    )


def circle(n: int) -> Track:
    """``n`` gates evenly spaced on a circle, counter-clockwise, heights varying."""
    radius = max(5.0, GATE_SPACING * n / (2 * math.pi))
    gates = []
    for i in range(n):
        theta = 2 * math.pi * i / n
        z = RACE_ALTITUDE + 0.5 * math.sin(2 * theta)
        gates.append(
            Gate(position=(radius * math.cos(theta), radius * math.sin(theta), z),
                 yaw=theta + math.pi / 2)
        )
    margin = radius + 4.0
    return Track(
        name=f"circle-{n}",
        description=f"{n} gates on a {radius:.1f} m circle, one every {360 / n:g} deg",
        gates=gates,
        start_position=(radius, -2.5, gates[0].position[2]),
        start_yaw=math.pi / 2,
        arena_min=(-margin, -margin, 0.0),
        arena_max=(margin, margin, 5.0),
    )


def split_s() -> Track:
    """Seven gates; the fourth and fifth stand at the same x, y, 3.4 m and 1.42 m high,
    passed in opposite directions, so the drone must dive back under."""
    spec = [
        ((4.0, 0.0, 1.5), 0.0),
        ((9.0, 1.5, 2.2), 0.0),
        ((14.0, 0.0, 3.0), 0.0),
        ((18.0, 0.0, 3.4), 0.0),
        ((18.0, 0.0, 1.42), math.pi),
        ((12.0, -3.0, 1.5), math.pi),
        ((6.0, -3.0, 1.5), math.pi),
    ]
    return Track(
        name="split-s",
        description="seven gates with a split-S: a dive from 3.4 m back through 1.42 m",
        gates=[Gate(position=p, yaw=y) for p, y in spec],
        start_position=(0.0, 0.0, 1.5),
        arena_min=(-3.0, -7.0, 0.0),
        arena_max=(24.0, 6.0, 6.0),
    )


def hover() -> Track:
    """Sanity task: reach the point (0, 0, 1.5) from 1 m below and hold it."""
    return Track(
        name="hover",
        description="reach and hold (0, 0, 1.5); the PPO and controller sanity check",
        task="hover",
        gates=[Gate(position=(0.0, 0.0, 1.5))],
        start_position=(0.0, 0.0, 0.5),
        arena_min=(-4.0, -4.0, 0.0),
        arena_max=(4.0, 4.0, 4.0),
    )


def random_track(n: int, seed: int = 0) -> Track:
    """``n`` gates placed by a seeded random walk: 4-7 m steps, turns up to 60 deg,
    heights 1-3 m; candidates that overlap earlier gates are redrawn."""
    rng = np.random.default_rng(seed)
    for _attempt in range(200):
        gates: list[Gate] = []
        pos, heading = np.array([0.0, 0.0]), 0.0
        ok = True
        for _ in range(n):
            for _try in range(50):
                h = heading + rng.uniform(-math.pi / 3, math.pi / 3)
                step = rng.uniform(4.0, 7.0)
                cand = pos + step * np.array([math.cos(h), math.sin(h)])
                z = rng.uniform(1.0, 3.0)
                far = all(
                    np.linalg.norm(np.subtract((cand[0], cand[1], z), g.position)) > 3.0
                    for g in gates
                )
                if far:
                    break
            else:
                ok = False
                break
            gates.append(Gate(position=(float(cand[0]), float(cand[1]), float(z))))
            pos, heading = cand, h
        if ok:
            yaws = racing_line_yaws((0.0, 0.0), [g.position[:2] for g in gates])
            gates = [g.model_copy(update={"yaw": yaw}) for g, yaw in zip(gates, yaws, strict=True)]
            xy = np.array([g.position[:2] for g in gates] + [[0.0, 0.0]])
            lo, hi = xy.min(axis=0) - 5.0, xy.max(axis=0) + 5.0
            return Track(
                name=f"random-{n}-seed{seed}",
                description=f"{n} gates placed by a random walk, seed {seed}",
                gates=gates,
                start_position=(0.0, 0.0, RACE_ALTITUDE),
                start_yaw=gates[0].yaw,
                arena_min=(float(lo[0]), float(lo[1]), 0.0),
                arena_max=(float(hi[0]), float(hi[1]), 5.0),
            )
    raise IcarusUserError(f"could not place {n} random gates with seed {seed}; try another seed")


MAX_GENERATED_GATES = 50

# name pattern -> (generator, help). Generators take the gate count (and seed).
_FAMILIES: dict[str, tuple[Callable[..., Track], str]] = {
    "straight": (straight, "N gates in a line, 5 m apart"),
    "slalom": (slalom, "N gates alternating left and right"),
    "circle": (circle, "N gates on a circle, counter-clockwise"),
    "random": (random_track, "N gates by a seeded random walk (random-N-seedS)"),
}
_FIXED: dict[str, Callable[[], Track]] = {"split-s": split_s, "hover": hover}
_FAMILY_RE = re.compile(r"^(?P<family>[a-z]+)-(?P<n>\d+)(?:-seed(?P<seed>\d+))?$")


def builtin_track_names() -> list[str]:
    """Names to show users; families with their gate count as N."""
    return [f"{family}-N" for family in _FAMILIES] + list(_FIXED)


def builtin_track_help() -> dict[str, str]:
    out = {f"{family}-N": text for family, (_, text) in _FAMILIES.items()}
    out.update({name: (fn.__doc__ or "").split("\n")[0] for name, fn in _FIXED.items()})
    return out


def get_track(name_or_path: str | Path | Track) -> Track:
    """A built-in track by name, or a track read from a TOML file."""
    from .errors import did_you_mean

    if isinstance(name_or_path, Track):
        return name_or_path
    name = str(name_or_path)
    if name in _FIXED:
        return _FIXED[name]()
    match = _FAMILY_RE.match(name)
    if match and match["family"] in _FAMILIES:
        n = int(match["n"])
        if not 1 <= n <= MAX_GENERATED_GATES:
            raise IcarusUserError(
                f"track {name!r}: gate count must be 1..{MAX_GENERATED_GATES}, got {n}"
            )
        generator = _FAMILIES[match["family"]][0]
        if match["seed"] is not None:
            if match["family"] != "random":
                raise IcarusUserError(f"track {name!r}: only random-N takes a -seedS suffix")
            return generator(n, int(match["seed"]))
        return generator(n)
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        return load_track_file(path)
    examples = [f"{f}-{n}" for f in _FAMILIES for n in (3, 5, 8, 10)] + list(_FIXED)
    close = did_you_mean(name, examples).rpartition(" (")[2]
    hint = f" ({close}" if "did you mean" in close else ""
    raise IcarusUserError(
        f"unknown track {name!r}: not a built-in name and not a .toml file; built-in: "
        f"{', '.join(builtin_track_names())} (N = gate count){hint}"
    )


def load_track_file(path: Path) -> Track:
    """Read and validate a TOML track; errors name the file, the field and the fix."""
    from .files import load_toml_model

    return load_toml_model(path, Track, "track", "; see docs/tracks.md for the format")
