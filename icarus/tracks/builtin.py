"""Built-in tracks by name (``straight-3``, ``circle-8``, ``random-6-seed2``, ``split-s``,
``gen-seed7`` ...) and ``get_track``, which also reads TOML files."""

from __future__ import annotations

import math

import numpy as np

from ..errors import IcarusUserError
from .model import Gate, Track, orient_gates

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


def grandprix_17() -> Track:
    """A competition-like course: 17 gates of 1.5 m over 251 m, an 11 m climb, one lean.

    Built from teams' public measurements of the 2026 AI Grand Prix second-round course
    (docs/tracks.md; not an official map): legs 8.3-22.5 m (median 15.3), turns up to
    76.5 degrees (mean 32) with 10-12 m exits after the sharpest, an 11 m climb over the
    first 8 gates, gate 12 leaning 22 degrees; gates 1.5 m inside, 2.7 m outside."""

    legs = [12.0, 15.3, 18.2, 15.8, 16.8, 20.4, 15.3, 13.2, 22.5, 8.3, 11.0, 16.5, 14.6,
            17.3, 12.4, 10.5, 10.9]  # start -> gate 0, gate 0 -> gate 1, ...; 251.0 m
    turns = [20.0, -35.0, 15.0, 40.0, -25.0, 30.0, -10.0, 45.0, -20.0, 76.5, 30.0, -15.0,
             12.0, -5.0, -70.0, 65.0]  # heading change at gates 0..15, deg
    heights = [2.0, 3.5, 5.2, 6.8, 8.4, 10.3, 11.8, 13.0, 11.0, 9.5, 8.0, 6.2, 5.0, 3.8,
               3.0, 2.5, 2.2]
    pos, heading = np.array([0.0, 0.0, 2.0]), 0.0
    specs = []
    for i, leg in enumerate(legs):
        step = np.array([math.cos(heading), math.sin(heading), 0.0])
        flat = math.sqrt(max(leg ** 2 - (heights[i] - pos[2]) ** 2, 1.0))
        pos = pos + flat * step
        pos[2] = heights[i]
        specs.append({"position": pos.copy(), "yaw": None, "size": 1.5, "frame": 0.6,
                      "roll": math.radians(22.0) if i == 12 else 0.0, "split": None})
        if i < len(turns):
            heading += math.radians(turns[i])
    gates = orient_gates(specs, np.array([0.0, 0.0, 2.0]))
    xy = np.array([g.position[:2] for g in gates] + [[0.0, 0.0]])
    lo, hi = xy.min(axis=0) - 8.0, xy.max(axis=0) + 8.0
    return Track(
        name="grandprix-17",
        description="17 gates, 251 m, 11 m climb, one 22 deg lean: built from teams' public "
                    "measurements of the 2026 AI Grand Prix round-2 course (not official)",
        gates=gates,
        start_position=(0.0, 0.0, 2.0),
        arena_min=(float(lo[0]), float(lo[1]), 0.0),
        arena_max=(float(hi[0]), float(hi[1]), 22.0),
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
