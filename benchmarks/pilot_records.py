"""Fly every shipped pilot on its own course and record what it does: the file behind the
success and episode time `icarus pilots` shows (``policies.catalog.pilot_catalog``).

    python benchmarks/pilot_records.py --episodes 100 --out benchmarks/results/pilots.json

Each pilot flies `icarus eval --policy NAME` from its course's start, with its own env
settings (its file's episode time, drone and camera), on the first backend it is meant for;
a generalist flies ``--episodes`` held-out generated tracks (seeds from 1,000,000), one
episode each. Re-run it whenever a change alters flights (a pilot shipped, the race rules).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path

from typer.testing import CliRunner

HELD_OUT_SEED = 1_000_000


def eval_args(name: str, meta: dict, episodes: int, seed: int) -> list[str]:
    """The `icarus eval` arguments that fly pilot ``name`` on its own course."""
    backend = (meta.get("intended_for") or [meta.get("backend") or "mujoco"])[0]
    args = ["eval", "--policy", name, "--backend", backend, "--quiet"]
    if meta.get("track") == "generated":
        return args + ["--tracks", "generated", "--count", str(episodes),
                       "--seed", str(HELD_OUT_SEED)]
    return args + ["--episodes", str(episodes), "--seed", str(seed)]


def pilot_records(episodes: int, seed: int, names: list[str] | None = None) -> dict[str, dict]:
    from icarus.cli import app
    from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta

    records = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names or list(SHIPPED_PILOTS):
            meta = pilot_file_meta(name)
            out = Path(tmp) / f"{name}.json"
            args = eval_args(name, meta, episodes, seed)
            result = CliRunner().invoke(app, [*args, "--json", str(out)],
                                        catch_exceptions=False)
            if result.exit_code != 0:
                raise SystemExit(f"{name}: icarus {shlex.join(args)} failed:\n{result.output}")
            report = json.loads(out.read_text())
            m = report["metrics"]
            records[name] = {
                "command": "icarus " + shlex.join(args),
                "course": report.get("track"), "backend": report.get("backend"),
                "episodes": report["episodes"],
                "episode_time_s": report.get("episode_time"),
                "start": report["start"],
                "success_rate_pct": m["success_rate_pct"],
                "gates_completed_pct": m["gates_completed_pct"],
                "crash_rate_pct": m["crash_rate_pct"],
                "avg_lap_time": m.get("avg_lap_time"),
            }
            print(f"{name}: {m['success_rate_pct']:.0f} % of {report['episodes']} on "
                  f"{report.get('track')}", flush=True)
    return records


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pilot", action="append", help="only these pilots (default: all)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    from icarus.bench import provenance

    command = "python benchmarks/pilot_records.py " + shlex.join(sys.argv[1:])
    records = pilot_records(args.episodes, args.seed, args.pilot)
    args.out.write_text(json.dumps({**provenance(command), "pilots": records}, indent=1,
                                   sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
