"""The shipped pilots as ``icarus pilots`` lists them: each file's metadata, its episode
time and its recorded success on its own course (benchmarks/results/pilots.json)."""

from __future__ import annotations

import json
from pathlib import Path

from .loader import shipped_pilots

PILOT_RECORDS = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "pilots.json"


def pilot_catalog(records: Path = PILOT_RECORDS) -> list[dict]:
    """Each shipped pilot (``loader.shipped_pilots``) with what its flights depend on and
    what it did on its own course: ``episode_time_s`` (its file's episode time, else the
    env's default, ``episode_time_from`` says which), ``record`` (the recorded flight of
    ``records``: success, gates, lap time, episodes, backend, the commit it ran on; None
    where the pilot has no record) and ``finishes_a_lap`` (whether any recorded episode
    finished; None without a record)."""
    from icarus.env import EnvConfig


    measured: dict = {}
    provenance: dict = {}
    if records.is_file():
        try:
            data = json.loads(records.read_text())
            measured = data.get("pilots", {})
            provenance = {k: data.get(k) for k in ("commit", "clean")}
        except (OSError, ValueError, AttributeError):
            measured = {}
    out = []
    for entry in shipped_pilots():
        own = entry.get("episode_time")
        row = measured.get(entry["name"])
        record = None
        if isinstance(row, dict) and "success_rate_pct" in row:
            record = {key: row.get(key) for key in (
                "success_rate_pct", "gates_completed_pct", "crash_rate_pct", "avg_lap_time",
                "episodes", "course", "backend", "start", "episode_time_s", "command")}
            record |= provenance | {"file": str(records)}
        out.append({
            **entry,
            "episode_time_s": float(own) if own is not None else EnvConfig().episode_time,
            "episode_time_from": "pilot file" if own is not None else "env default",
            "record": record,
            "finishes_a_lap": None if record is None else record["success_rate_pct"] > 0,
        })
    return out
