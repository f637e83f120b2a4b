"""Where each env's track comes from, episode by episode.

A ``TrackSource`` hands the env a track for every env it (re)starts:

- ``FixedTrack``: one track for every env and episode (``make_env(track="circle-8")``);
- ``TrackList``: env i starts on ``tracks[i % len]`` (so an evaluation covers the list in
  order), and every later episode draws a track of the list uniformly;
- ``GeneratedTracks``: every episode a track from the procedural generator
  (``icarus.tracks.generator``), its seed drawn from the source's seed range and its
  difficulty level from the level weights a curriculum sets; with ``replay`` > 0, a share
  of the episodes fly again a track the pilot recently failed (failed-track replay).

Draws use the env's own track stream, so they are reproducible and do not move the other
random sources. Each draw also names the track (``ids``: its index in the list, or its
generator seed) and its difficulty level, which the env reports in ``info``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import IcarusUserError
from .model import Track
from .names import get_track


@dataclass
class TrackDraw:
    """Tracks for some envs, with an id and a difficulty level each."""

    tracks: list[Track]
    ids: np.ndarray  # (k,) int64
    levels: np.ndarray  # (k,) int64
    replayed: np.ndarray | None = None  # (k,) bool: drawn from the failed-track replay

    def __post_init__(self) -> None:
        if self.replayed is None:
            self.replayed = np.zeros(len(self.tracks), dtype=bool)


class TrackSource(ABC):
    """Hands out a track per env and episode."""

    #: True when every env flies the same track every episode (nothing to draw).
    fixed: bool = False

    @property
    @abstractmethod
    def name(self) -> str:
        """What the env flies, for logs and reports."""

    @property
    @abstractmethod
    def max_gates(self) -> int:
        """The most gates any track of this source has (the padding of the batch)."""

    @property
    @abstractmethod
    def hover(self) -> bool:
        """Whether the tracks are hover tasks."""

    @abstractmethod
    def first(self, num_envs: int, rng: np.random.Generator) -> TrackDraw:
        """Tracks for every env at construction (or ``set_track``)."""

    @abstractmethod
    def draw(self, count: int, rng: np.random.Generator) -> TrackDraw:
        """Tracks for ``count`` envs that start a new episode."""

    def finished(self, ids: np.ndarray, levels: np.ndarray, success: np.ndarray) -> None:
        """The outcome of episodes that just ended on tracks of this source (``ids`` and
        ``levels`` as drawn). A source that learns from them (failed-track replay)
        overrides this; the others ignore it."""
        return None


class FixedTrack(TrackSource):
    """One track for everyone."""

    fixed = True

    def __init__(self, track: Track) -> None:
        self.track = track

    @property
    def name(self) -> str:
        return self.track.name

    @property
    def max_gates(self) -> int:
        return self.track.num_gates

    @property
    def hover(self) -> bool:
        return self.track.task == "hover"

    def first(self, num_envs: int, rng: np.random.Generator) -> TrackDraw:
        return self.draw(num_envs, rng)

    def draw(self, count: int, rng: np.random.Generator) -> TrackDraw:
        zeros = np.zeros(count, dtype=np.int64)
        return TrackDraw([self.track] * count, zeros, zeros.copy())


class TrackList(TrackSource):
    """A list of tracks: env i starts on ``tracks[i % len]``; later episodes draw uniformly."""

    def __init__(self, tracks: list[Track], name: str | None = None) -> None:
        if not tracks:
            raise IcarusUserError("an empty list of tracks; give at least one track")
        kinds = {t.task for t in tracks}
        if len(kinds) > 1:
            raise IcarusUserError(
                "the list mixes hover and race tracks; hover and race tracks cannot share one env")
        self.tracks = list(tracks)
        self._name = name or f"{len(tracks)} tracks ({tracks[0].name}, ...)"

    @property
    def name(self) -> str:
        return self._name

    @property
    def max_gates(self) -> int:
        return max(t.num_gates for t in self.tracks)

    @property
    def hover(self) -> bool:
        return self.tracks[0].task == "hover"

    def first(self, num_envs: int, rng: np.random.Generator) -> TrackDraw:
        ids = np.arange(num_envs, dtype=np.int64) % len(self.tracks)
        return TrackDraw([self.tracks[i] for i in ids], ids, np.zeros(num_envs, dtype=np.int64))

    def draw(self, count: int, rng: np.random.Generator) -> TrackDraw:
        ids = rng.integers(0, len(self.tracks), size=count).astype(np.int64)
        return TrackDraw([self.tracks[i] for i in ids], ids, np.zeros(count, dtype=np.int64))


class GeneratedTracks(TrackSource):
    """A new generated track every episode: seed drawn uniformly from ``seeds`` = [lo, hi),
    difficulty level drawn from ``level_weights`` (levels of ``config.level``; the default,
    a single level, is the config itself). Tracks are cached by (level, seed), so a range of
    a few ten thousand seeds costs each generation (about 3 ms) once.

    **Failed-track replay** (``replay`` > 0): the source keeps the (level, seed) of the
    last ``replay_size`` tracks an episode failed on (``finished``), and each new episode
    flies one of them, drawn uniformly, with probability ``replay`` (the others draw as
    above). A replayed track that is finished leaves the buffer; one failed again moves to
    its newest end; past ``replay_size`` the oldest failure leaves. The pilot so spends
    more of its training on what it cannot fly yet (the prioritized level replay of Jiang
    et al. 2021, with failure as the score). With ``replay`` = 0 the draws are the same,
    number for number, as a source without replay.
    """

    def __init__(self, config=None, seeds: tuple[int, int] = (0, 20_000), levels: int = 1,
                 level_weights: list[float] | None = None, replay: float = 0.0,
                 replay_size: int = 1024) -> None:
        from .generator import GenerationStats, GeneratorConfig

        lo, hi = int(seeds[0]), int(seeds[1])
        if not 0 <= lo < hi:
            raise IcarusUserError(f"track seeds must be a range [lo, hi) with 0 <= lo < hi, "
                                  f"got [{lo}, {hi})")
        if levels < 1:
            raise IcarusUserError(f"levels must be at least 1, got {levels}")
        if not 0.0 <= replay < 1.0:
            raise IcarusUserError(f"replay = {replay}: the share of episodes that replay a "
                                  "failed track must be in [0, 1); 0.25, say (0 turns it off)")
        if replay_size < 1:
            raise IcarusUserError(f"replay_size = {replay_size}: the failed-track buffer "
                                  "needs room for at least 1 track; 1024, say")
        self.config = config or GeneratorConfig()
        self.seeds = (lo, hi)
        self.levels = levels
        self.level_configs = [self.config.level(k, levels) for k in range(levels)]
        self.stats = GenerationStats()
        self._cache: dict[tuple[int, int], Track] = {}
        self.replay = float(replay)
        self.replay_size = int(replay_size)
        self._failed: dict[tuple[int, int], None] = {}  # (level, seed), oldest first
        self.set_level_weights(level_weights)

    def set_level_weights(self, weights: list[float] | np.ndarray | None) -> None:
        """Probabilities of the levels for the next draws (a curriculum sets them)."""
        w = np.ones(self.levels) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != (self.levels,) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise IcarusUserError(f"level weights must be {self.levels} non-negative numbers "
                                  f"with a positive sum, got {list(np.atleast_1d(w))}")
        self.level_weights = w / w.sum()

    @property
    def name(self) -> str:
        lo, hi = self.seeds
        levels = f", {self.levels} levels" if self.levels > 1 else ""
        replay = f", replay {self.replay:g}" if self.replay > 0 else ""
        return f"generated (seeds {lo}..{hi - 1}{levels}{replay})"

    @property
    def max_gates(self) -> int:
        return self.config.gates[1]

    @property
    def hover(self) -> bool:
        return False

    def track(self, level: int, seed: int) -> Track:
        key = (level, seed)
        if key not in self._cache:
            from .generator import generate

            track, stats = generate(self.level_configs[level], seed)
            self.stats.merge(stats)
            self._cache[key] = track
        return self._cache[key]

    def first(self, num_envs: int, rng: np.random.Generator) -> TrackDraw:
        return self.draw(num_envs, rng)

    def draw(self, count: int, rng: np.random.Generator) -> TrackDraw:
        levels = (rng.choice(self.levels, size=count, p=self.level_weights) if self.levels > 1
                  else np.zeros(count, dtype=np.int64))
        seeds = rng.integers(self.seeds[0], self.seeds[1], size=count)
        replayed = np.zeros(count, dtype=bool)
        if self.replay > 0 and self._failed:
            replayed = rng.random(count) < self.replay
            failed = list(self._failed)
            for i, j in zip(np.flatnonzero(replayed),
                            rng.integers(0, len(failed), size=int(replayed.sum())),
                            strict=True):
                levels[i], seeds[i] = failed[j]
        tracks = [self.track(int(k), int(s)) for k, s in zip(levels, seeds, strict=True)]
        return TrackDraw(tracks, seeds.astype(np.int64), np.asarray(levels, dtype=np.int64),
                         replayed)

    def finished(self, ids: np.ndarray, levels: np.ndarray, success: np.ndarray) -> None:
        if self.replay <= 0:
            return
        for seed, level, ok in zip(np.asarray(ids).tolist(), np.asarray(levels).tolist(),
                                   np.asarray(success).tolist(), strict=True):
            key = (int(level), int(seed))
            self._failed.pop(key, None)
            if not ok:
                self._failed[key] = None
        while len(self._failed) > self.replay_size:
            del self._failed[next(iter(self._failed))]

    @property
    def failed_tracks(self) -> list[tuple[int, int]]:
        """The replay buffer: (level, seed) of the failed tracks, oldest first (a checkpoint
        saves it, so a resumed run replays the same tracks)."""
        return list(self._failed)

    def load_replay_state(self, state: list[list[int]]) -> None:
        """Restore ``failed_tracks`` from a checkpoint (the newest ``replay_size`` entries,
        should it be smaller now)."""
        keys = [(int(level), int(seed)) for level, seed in state]
        keys = [k for k in keys if 0 <= k[0] < self.levels][-self.replay_size:]
        self._failed = dict.fromkeys(keys)


def as_track_source(track: str | Path | Track | list | TrackSource) -> TrackSource:
    """A source from what ``make_env(track=...)`` takes: a name or file (one track), a
    ``Track``, a list of those, or a source (a ``GeneratedTracks``, say)."""
    if isinstance(track, TrackSource):
        return track
    if isinstance(track, list | tuple):
        tracks = [get_track(t) for t in track]
        return FixedTrack(tracks[0]) if len(tracks) == 1 else TrackList(tracks)
    return FixedTrack(get_track(track))
