"""Tracks: the model and its TOML format (``model``), the built-in tracks (``builtin``),
names to tracks (``names``: ``get_track``), the procedural generator (``generator``),
per-env track sources (``source``) and the batched arrays the race logic reads
(``batch``)."""

from .batch import TrackBatch
from .builtin import racing_line_yaws
from .model import MAX_LEAN, Gate, Track, gate_axes, load_track_file
from .names import builtin_track_help, builtin_track_names, get_track

__all__ = [
    "MAX_LEAN", "Gate", "Track", "TrackBatch", "builtin_track_help", "builtin_track_names",
    "gate_axes", "get_track", "load_track_file", "racing_line_yaws",
]
