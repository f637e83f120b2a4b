"""The procedural track generator: seeded, parameterized, validated, feasible.

``generate(config, seed)`` builds a course in a local frame, leg by leg:
3-20 gates, legs of 4-25 m, turns up to 90 degrees between legs (so a
short leg after a sharp turn is a short exit), climbs and dives along the
legs (the altitude stays within ``max_climb`` over the course), split-S
reversals (a gate above a gate, the lower passed in the opposite direction)
and gates of 0.8-1.5 m openings, some leaning by up to 30 degrees. Each gate
faces along the racing line (the bisector of its incoming and outgoing legs,
pitched with the climb). The course is then turned to a random heading and
moved anywhere in a square arena of ``arena`` metres.

A draw is kept only if it passes, in this order (the first failure names the
rejection reason, counted in ``GenerationStats``):

- ``arena``: the course, turned, fits the arena with ``ARENA_MARGIN`` to spare;
- ``model``: the validation every TOML track gets (ground, arena, overlaps);
- ``start``: the start pose lies at least ``start_clearance`` before gate 0;
- ``approach``: no other gate's frame stands within ``approach`` metres in front
  of a gate's opening;
- ``line``: the racing line (gate centres joined in order, with a loop at each
  split-S) flown through the race logic itself passes every gate in order and
  touches no frame;
- ``feasible``: for the drone named in the config, every turn can be flown at
  ``min_speed`` with the available acceleration (thrust-to-weight, tilted at
  constant altitude, with a 70 % margin) and body rate, and every split-S loop
  with the thrust it needs at its bottom.

Rejected draws are redrawn from the same seeded stream, so a seed always gives
the same track. ``level`` derives easier generators for a curriculum: level 0
is short, flat, wide and gentle; the top level is the config itself.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import IcarusUserError
from ..state import GRAVITY
from .model import Gate, Track, orient_gates

REASONS = ("arena", "model", "start", "approach", "line", "feasible")
MAX_ATTEMPTS = 1000
FEASIBILITY_MARGIN = 0.7  # of the acceleration and rate the drone has
ARENA_MARGIN = 8.0  # m between the course (gates, start) and the arena walls
CEILING_MARGIN = 8.0  # m between the highest gate centre and the arena ceiling (room to loop)


class GeneratorConfig(BaseModel):
    """Parameters of the generator (``[train.generator]`` in a run config). Defaults: the
    full difficulty the generalist is measured at."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    gates: tuple[int, int] = Field((3, 20), description="Gate count range, inclusive.")
    leg: tuple[float, float] = Field((4.0, 25.0), description="Leg length range, m.")
    max_turn_deg: float = Field(90.0, ge=0, le=150, description="Largest turn between legs.")
    max_climb: float = Field(11.0, ge=0, le=40, description="Altitude range of the gate "
                             "centres and the start over a course, m.")
    max_slope_deg: float = Field(25.0, ge=0, le=60, description="Steepest leg, deg.")
    split_s: float = Field(0.1, ge=0, le=1, description="Chance of a split-S at a gate slot.")
    gate_size: tuple[float, float] = Field((0.8, 1.5), description="Opening side range, m.")
    frame_width: tuple[float, float] = Field((0.1, 0.3), description="Frame band range, m.")
    max_lean_deg: float = Field(30.0, ge=0, le=30, description="Largest gate roll, deg.")
    lean_probability: float = Field(0.3, ge=0, le=1, description="Chance a gate leans.")
    start_altitude: tuple[float, float] = Field((1.5, 3.0), description="Start height, m.")
    min_altitude: float = Field(1.5, gt=0, description="Lowest gate centre, m.")
    arena: float = Field(100.0, gt=10, le=10_000, description="Side of the square arena, m.")
    start_clearance: float = Field(3.0, ge=1, description="Start at least this far before "
                                   "gate 0 along its passage direction, m.")
    approach: float = Field(2.0, ge=0, description="Clear space in front of every gate, m.")
    drone: str = Field("racer", description="Drone (preset or file) the feasibility check uses.")
    min_speed: float = Field(3.0, gt=0, description="Speed every turn must allow, m/s.")

    @model_validator(mode="after")
    def _ranges(self) -> GeneratorConfig:
        for name in ("gates", "leg", "gate_size", "frame_width", "start_altitude"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name}: the range must be [low, high] with low <= high, "
                                 f"got [{lo}, {hi}]")
        if self.gates[0] < 1 or self.gates[1] > 50:
            raise ValueError(f"gates: counts must lie in 1..50, got {list(self.gates)}")
        if self.leg[0] <= 0:
            raise ValueError(f"leg: lengths must be positive, got {list(self.leg)}")
        if self.gate_size[0] <= 0 or self.gate_size[1] > 10:
            raise ValueError(f"gate_size: sides must lie in (0, 10] m, got {list(self.gate_size)}")
        return self

    def level(self, k: int, levels: int) -> GeneratorConfig:
        """Level ``k`` of ``levels`` (0 easiest; ``levels - 1`` is this config): fewer gates,
        longer legs, gentler turns and climbs, wider upright gates, no split-S at level 0."""
        if not 0 <= k < levels:
            raise IcarusUserError(f"generator level {k} is outside 0..{levels - 1} ({levels} "
                                  "levels; [tracks] levels sets how many)")
        t = 1.0 if levels == 1 else k / (levels - 1)

        def lerp(easy: float, hard: float) -> float:
            return easy + t * (hard - easy)

        top = max(self.gates[0], round(lerp(min(self.gates[1], 5), self.gates[1])))
        return self.model_copy(update={
            "gates": (self.gates[0], top),
            "leg": (lerp(max(self.leg[0], min(8.0, self.leg[1])), self.leg[0]), self.leg[1]),
            "max_turn_deg": lerp(min(30.0, self.max_turn_deg), self.max_turn_deg),
            "max_climb": lerp(0.0, self.max_climb),
            "max_slope_deg": lerp(0.0, self.max_slope_deg),
            "split_s": lerp(0.0, self.split_s),
            "gate_size": (lerp(self.gate_size[1], self.gate_size[0]), self.gate_size[1]),
            "max_lean_deg": lerp(0.0, self.max_lean_deg),
            "lean_probability": lerp(0.0, self.lean_probability),
        })


@dataclass
class GenerationStats:
    """Draws and rejections (by reason) over the tracks generated so far."""

    tracks: int = 0
    rejected: Counter = field(default_factory=Counter)

    @property
    def draws(self) -> int:
        return self.tracks + sum(self.rejected.values())

    @property
    def rejection_rate(self) -> float:
        return sum(self.rejected.values()) / self.draws if self.draws else 0.0

    def merge(self, other: GenerationStats) -> None:
        self.tracks += other.tracks
        self.rejected.update(other.rejected)

    def as_dict(self) -> dict:
        return {"tracks": self.tracks, "draws": self.draws,
                "rejection_rate": self.rejection_rate,
                "rejected": {r: self.rejected.get(r, 0) for r in REASONS}}


def _feasibility_limits(config: GeneratorConfig) -> tuple[float, float, float]:
    """(lateral acceleration, turn rate, vertical thrust) the check grants the drone."""
    from ..drone import resolve_drone

    drone = resolve_drone(config.drone)
    tw = drone.thrust_to_weight
    if tw <= 1.0:
        raise IcarusUserError(
            f"generator drone {drone.name!r} has thrust_to_weight {tw} <= 1: it cannot hover")
    lateral = FEASIBILITY_MARGIN * GRAVITY * math.sqrt(tw * tw - 1.0)
    rate = FEASIBILITY_MARGIN * float(min(drone.max_body_rate))
    return lateral, rate, FEASIBILITY_MARGIN * tw * GRAVITY


def _draw_course(config: GeneratorConfig, rng: np.random.Generator):
    """One candidate in the local frame: gate specs, line waypoints, start altitude."""
    n = int(rng.integers(config.gates[0], config.gates[1] + 1))
    z_lo = config.min_altitude
    z_hi = z_lo + config.max_climb  # every gate centre and the start within max_climb
    z0 = float(np.clip(rng.uniform(*config.start_altitude), z_lo, max(z_hi, z_lo)))
    max_turn, max_slope = math.radians(config.max_turn_deg), math.radians(config.max_slope_deg)
    pos, heading = np.array([0.0, 0.0, z0]), 0.0
    gates: list[dict] = []  # position, yaw (None: along the line), split partner flag
    while len(gates) < n:
        if gates:
            heading += float(rng.uniform(-max_turn, max_turn))
        leg = float(rng.uniform(*config.leg))
        size = float(rng.uniform(*config.gate_size))
        frame = float(rng.uniform(*config.frame_width))
        direction = np.array([math.cos(heading), math.sin(heading), 0.0])
        drop = float(rng.uniform(2.5, 4.0)) + size  # split-S: the upper gate above the lower
        split = (n - len(gates) >= 2 and gates and rng.random() < config.split_s
                 and drop <= z_hi - z_lo)
        if split:
            z_top = float(np.clip(pos[2] + rng.uniform(0.0, drop), z_lo + drop, z_hi))
            top = pos + leg * direction
            top[2] = z_top
            bottom = top.copy()
            bottom[2] = z_top - drop
            gates.append({"position": top, "yaw": heading, "size": size, "frame": frame,
                          "split": "top"})
            gates.append({"position": bottom, "yaw": heading + math.pi, "size": size,
                          "frame": frame, "split": "bottom"})
            pos, heading = bottom, heading + math.pi
            continue
        slope = float(rng.uniform(-max_slope, max_slope))
        nxt = pos + leg * direction
        nxt[2] = float(np.clip(pos[2] + leg * math.tan(slope), z_lo, z_hi))
        lean = (float(rng.uniform(-1.0, 1.0)) * math.radians(config.max_lean_deg)
                if rng.random() < config.lean_probability else 0.0)
        gates.append({"position": nxt, "yaw": None, "size": size, "frame": frame,
                      "roll": lean, "split": None})
        pos = nxt
    return gates, z0


def is_reversal(a: Gate, b: Gate) -> bool:
    """A split-S pair: ``b`` stands (about) below or above ``a`` and faces the other way."""
    apart = np.subtract(a.position, b.position)
    return (float(np.hypot(apart[0], apart[1])) < 1.0 and abs(apart[2]) > 1.0
            and float(a.normal @ b.normal) < -0.5)


def racing_line(track: Track) -> np.ndarray:
    """(M, 3) waypoints of the racing line: start, each gate centre in order, with a loop
    (out past the upper gate, down, back through the lower) at each reversal."""
    pts = [np.asarray(track.start_position, dtype=np.float64)]
    gates = track.gates
    for i, g in enumerate(gates):
        c = np.asarray(g.position, dtype=np.float64)
        if i > 0 and is_reversal(gates[i - 1], g):
            prev = np.asarray(gates[i - 1].position, dtype=np.float64)
            reach = max(2.0, 0.5 * float(np.linalg.norm(c - prev)))
            pts.append(prev + reach * gates[i - 1].normal)
            pts.append(c - reach * g.normal)
        pts.append(c)
    return np.array(pts)


def _line_flies(track: Track) -> bool:
    """The racing line, flown through the race logic, passes every gate in order, no frame."""
    from ..race import gate_events, plane_crossings
    from .batch import TrackBatch

    pts = racing_line(track)
    # nudge every waypoint through its gate so a segment ending on a plane counts once
    prev, new = pts[:-1], pts[1:]
    m = prev.shape[0]
    one = TrackBatch.from_tracks([track])
    batch = TrackBatch(**{name: (np.repeat(getattr(one, name), m, axis=0) if name != "hover"
                                 else one.hover) for name in one.__dataclass_fields__})
    forward, _, radial = plane_crossings(prev, new, batch)
    _, frame_hit = gate_events(prev, new, batch, np.zeros(m, dtype=np.int64))
    if frame_hit.any():
        return False
    inside = forward & (radial < batch.half_size)
    segment = -1
    for k in range(track.num_gates):
        later = np.flatnonzero(inside[segment + 1:, k])
        if later.size == 0:
            return False
        segment += 1 + int(later[0])
    return True


def _approach_clear(track: Track, depth: float) -> bool:
    """No other gate's frame (corners or centre) within ``depth`` in front of each opening."""
    if depth <= 0:
        return True
    axes = np.array([g.axes for g in track.gates])  # (G, 3, 3)
    centers = np.array([g.position for g in track.gates])
    outer = np.array([g.outer_half for g in track.gates])
    signs = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1], [0, 0]], dtype=np.float64)
    pts = (centers[:, None] + outer[:, None, None] * (signs[None, :, :1] * axes[:, None, 1]
                                                      + signs[None, :, 1:] * axes[:, None, 2]))
    rel = np.einsum("jpk,ick->ijpc", pts, axes) - np.einsum("ik,ick->ic", centers, axes)[
        :, None, None]  # gate i's axes: (G_i, G_j, 5 points, normal/lateral/up)
    ahead = (rel[..., 0] > -depth) & (rel[..., 0] < 0.0)
    beside = np.maximum(np.abs(rel[..., 1]), np.abs(rel[..., 2])) < outer[:, None, None] + 0.3
    blocked = (ahead & beside).any(axis=2)
    np.fill_diagonal(blocked, False)
    return not blocked.any()


def _feasible(track: Track, limits: tuple[float, float, float], v: float) -> bool:
    lateral, rate, thrust = limits
    pts = racing_line(track)
    legs = np.diff(pts, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    units = legs / np.maximum(lengths[:, None], 1e-9)
    for i in range(len(legs) - 1):
        cos = float(np.clip(units[i] @ units[i + 1], -1.0, 1.0))
        turn = math.acos(cos)
        if turn < 1e-3:
            continue
        if turn > math.radians(150):  # the split-S loop's corners: a half loop overall
            continue
        radius = 0.5 * min(lengths[i], lengths[i + 1]) / math.tan(turn / 2)
        if v * v / radius > lateral or v / radius > rate:
            return False
    for i, g in enumerate(track.gates[1:], start=1):
        prev = track.gates[i - 1]
        if is_reversal(prev, g):  # split-S: a half loop of this radius
            radius = 0.5 * abs(prev.position[2] - g.position[2])
            if v * v / radius + GRAVITY > thrust or v / radius > rate:
                return False
    return True


def generator_digest(config: GeneratorConfig) -> str:
    """Six hex digits of ``config``'s settings (a short, stable fingerprint)."""
    text = json.dumps(config.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:6]


def generated_track_name(config: GeneratorConfig | None, seed: int) -> str:
    """The name of the track of ``seed`` under ``config``: ``gen-seedS`` for the default
    config (the name ``get_track`` builds it from), ``gen-DIGEST-seedS`` for any other (a
    level of a curriculum included), so one name never means two tracks."""
    config = config or GeneratorConfig()
    if config == GeneratorConfig():
        return f"gen-seed{seed}"
    return f"gen-{generator_digest(config)}-seed{seed}"


def generate(config: GeneratorConfig | None = None, seed: int = 0, name: str | None = None
             ) -> tuple[Track, GenerationStats]:
    """The track of ``seed`` under ``config`` (named by ``generated_track_name`` unless
    ``name`` is given), and the draws it took."""
    config = config or GeneratorConfig()
    rng = np.random.default_rng(seed)
    limits = _feasibility_limits(config)
    stats = GenerationStats()
    half = config.arena / 2
    for _attempt in range(MAX_ATTEMPTS):
        specs, z0 = _draw_course(config, rng)
        heading = float(rng.uniform(-math.pi, math.pi))
        start = np.array([0.0, 0.0, z0])
        gates = orient_gates(specs, start)
        pts = np.array([start] + [g["position"] for g in specs])
        c, s = math.cos(heading), math.sin(heading)
        rot = np.array([[c, -s], [s, c]])
        xy = pts[:, :2] @ rot.T
        lo, hi = xy.min(axis=0) - ARENA_MARGIN, xy.max(axis=0) + ARENA_MARGIN
        room = 2 * half - (hi - lo)
        if (room < 0).any():
            stats.rejected["arena"] += 1
            continue
        shift = np.array([rng.uniform(-half - lo[0], half - hi[0]),
                          rng.uniform(-half - lo[1], half - hi[1])])
        z_top = float(pts[:, 2].max()) + CEILING_MARGIN
        label = name or generated_track_name(config, seed)
        try:
            local = Track(name=label, gates=gates, start_position=(0.0, 0.0, z0),
                          arena_min=(-1e5, -1e5, 0.0), arena_max=(1e5, 1e5, 1e4))
            moved = local.transformed((float(shift[0]), float(shift[1]), 0.0), heading, label)
            track = Track(**{**moved.model_dump(), "arena_min": (-half, -half, 0.0),
                             "arena_max": (half, half, max(z_top, 6.0)),
                             "description": f"generated (seed {seed}): {len(gates)} gates"})
        except ValidationError:
            stats.rejected["model"] += 1
            continue
        g0 = track.gates[0]
        ahead = float((np.asarray(track.start_position) - g0.position) @ g0.normal)
        if ahead > -config.start_clearance:
            stats.rejected["start"] += 1
            continue
        if not _approach_clear(track, config.approach):
            stats.rejected["approach"] += 1
            continue
        if not _line_flies(track):
            stats.rejected["line"] += 1
            continue
        if not _feasible(track, limits, config.min_speed):
            stats.rejected["feasible"] += 1
            continue
        stats.tracks += 1
        return track, stats
    raise IcarusUserError(
        f"the generator found no valid track for seed {seed} in {MAX_ATTEMPTS} draws "
        f"(rejected: {dict(stats.rejected)}); loosen the generator config (longer legs, "
        "gentler turns, a larger arena)")


def track_features(track: Track) -> dict[str, float]:
    """What makes a track hard, for failure analysis: sharpest turn (heading change between
    legs, deg; a split-S's reversal not counted), shortest and
    longest leg (m), climb (altitude range, m), largest lean (deg), smallest opening (m),
    split-S count, gate count, length of the racing line (m)."""
    pts = racing_line(track)
    lengths = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    flat = np.diff(pts[:, :2], axis=0)  # turns as the generator draws them: heading changes
    heading = np.arctan2(flat[:, 1], flat[:, 0])
    keep = np.linalg.norm(flat, axis=1) > 1e-6  # the vertical drop of a split-S loop has none
    heading = heading[keep]
    turns = np.degrees(np.abs(np.angle(np.exp(1j * np.diff(heading))))).tolist()
    gate_legs = np.linalg.norm(np.diff(np.array(
        [track.start_position] + [g.position for g in track.gates]), axis=0), axis=1)
    splits = sum(is_reversal(a, b)
                 for a, b in zip(track.gates, track.gates[1:], strict=False))
    turns_no_split = [t for t in turns if t <= 150.0]
    z = [g.position[2] for g in track.gates] + [track.start_position[2]]
    return {
        "max_turn_deg": max(turns_no_split, default=0.0),
        "min_leg_m": float(gate_legs.min()),
        "max_leg_m": float(gate_legs.max()),
        "climb_m": float(max(z) - min(z)),
        "max_lean_deg": math.degrees(max(max(abs(g.roll), abs(g.pitch)) for g in track.gates)),
        "min_gate_size_m": min(g.size for g in track.gates),
        "split_s": float(splits),
        "gates": float(track.num_gates),
        "length_m": float(lengths.sum()),
    }


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def gate_features(track: Track) -> list[dict[str, float]]:
    """What makes each gate hard, for a per-gate failure analysis, one dict per gate in
    course order: the leg into it (m, from the previous gate or the start), the turn into it
    (deg between the previous gate's passage direction, or the start heading, and its own:
    a split-S reversal is about 180), the turn out of it (to the next gate's direction; NaN
    at the last gate of a one-lap course, which has none), its height change from the
    previous gate (m, signed: a dive is negative), its opening (m), its lean (deg, largest
    of roll and pitch) and whether it is half of a split-S pair (0 or 1). Gate 0's leg, turn
    in and climb are from the start pose (its first lap's, on a lapped course)."""
    gates, n = track.gates, track.num_gates
    start_dir = np.array([math.cos(track.start_yaw), math.sin(track.start_yaw), 0.0])
    out = []
    for k, g in enumerate(gates):
        prev_pos = np.asarray(track.start_position) if k == 0 else gates[k - 1].position
        prev_dir = start_dir if k == 0 else gates[k - 1].normal
        if k + 1 < n:
            after = gates[k + 1]
        elif track.laps > 1:
            after = gates[0]
        else:
            after = None
        before = gates[k - 1] if k > 0 else (gates[-1] if track.laps > 1 else None)
        split = any(is_reversal(g, other) for other in (before, after) if other is not None)
        out.append({
            "leg_m": float(np.linalg.norm(np.subtract(g.position, prev_pos))),
            "turn_in_deg": _angle_deg(prev_dir, g.normal),
            "turn_out_deg": math.nan if after is None else _angle_deg(g.normal, after.normal),
            "climb_m": float(g.position[2] - prev_pos[2]),
            "size_m": float(g.size),
            "lean_deg": math.degrees(max(abs(g.roll), abs(g.pitch))),
            "split_s": float(split),
        })
    return out


#: First seed of the held-out tracks a run's own final evaluation flies (training ranges
#: should stay below it; ``icarus eval --tracks generated --seed S`` picks its own).
HELD_OUT_START = 1_000_000


def generated_tracks(config: GeneratorConfig | None, first_seed: int, count: int,
                     stats: GenerationStats | None = None) -> list[Track]:
    """The tracks of seeds ``first_seed .. first_seed + count - 1`` (rejections into
    ``stats``)."""
    out = []
    for seed in range(first_seed, first_seed + count):
        track, got = generate(config, seed)
        if stats is not None:
            stats.merge(got)
        out.append(track)
    return out


def held_out_tracks(config: GeneratorConfig | None, train_seeds: tuple[int, int],
                    count: int) -> list[Track]:
    """``count`` tracks from seeds no training in ``train_seeds`` used."""
    return generated_tracks(config, max(HELD_OUT_START, int(train_seeds[1])), count)


def seed_overlap(eval_seeds: tuple[int, int], train_seeds: tuple[int, int]) -> str | None:
    """Why two seed ranges [lo, hi) overlap, or None when they are disjoint."""
    lo, hi = max(eval_seeds[0], train_seeds[0]), min(eval_seeds[1], train_seeds[1])
    if lo >= hi:
        return None
    return (f"track seeds {eval_seeds[0]}..{eval_seeds[1] - 1} overlap the training range "
            f"{train_seeds[0]}..{train_seeds[1] - 1} ({hi - lo} shared)")
