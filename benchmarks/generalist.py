"""The generalist's headline figure: success on held-out generated tracks, two seed ranges.

    python benchmarks/generalist.py --count 1000 --out benchmarks/results/generalist.json

Flies ``icarus eval --policy generalist --tracks generated --count COUNT --seed S`` for each
seed range S (default 1,000,000 and 2,000,000: no training or validation seed is among
them), one episode per track, with the pilot's own env settings (its file's 60 s episodes),
and writes each range's report metrics under ``ranges.S`` with the code's provenance
(``icarus.bench.provenance``: the commit and whether the tree was clean), the file that
docs/results.md, README.md and configs/generalist-tanh-stage3.toml cite. About 6-10 minutes
per 1,000 tracks on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
import time
from pathlib import Path

SEEDS = (1_000_000, 2_000_000)
KEPT = ("success_rate_pct", "gates_completed_pct", "crash_rate_pct", "crash_causes",
        "avg_speed_at_gates", "avg_lap_time", "avg_gates_passed")


def eval_args(count: int, seed: int) -> list[str]:
    """The `icarus eval` arguments of one seed range."""
    return ["eval", "--policy", "generalist", "--tracks", "generated", "--count", str(count),
            "--seed", str(seed), "--quiet"]


def fly_range(count: int, seed: int) -> dict:
    """The metrics (``KEPT``) of the generalist on ``count`` tracks from ``seed``."""
    from typer.testing import CliRunner

    from icarus.cli import app

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "eval.json"
        args = eval_args(count, seed)
        start = time.perf_counter()
        result = CliRunner().invoke(app, [*args, "--json", str(out)], catch_exceptions=False)
        if result.exit_code != 0:
            raise SystemExit(f"icarus {shlex.join(args)} failed:\n{result.output}")
        report = json.loads(out.read_text())
    metrics = report["metrics"]
    return {"command": "icarus " + shlex.join(args), "tracks": report["episodes"],
            "episode_time_s": report.get("episode_time"), "start": report.get("start"),
            "wall_s": round(time.perf_counter() - start, 1),
            **{k: metrics.get(k) for k in KEPT}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=1000)
    parser.add_argument("--seed", type=int, action="append",
                        help="first seed of a range (repeatable; default 1000000 and 2000000)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if args.count < 1:
        raise SystemExit(f"--count {args.count}: fly at least one track")
    from icarus.bench import provenance

    command = "python benchmarks/generalist.py " + shlex.join(sys.argv[1:])
    record = {**provenance(command), "count": args.count, "ranges": {}}
    for seed in args.seed or SEEDS:
        record["ranges"][str(seed)] = row = fly_range(args.count, seed)
        print(f"seeds {seed}..: {row['success_rate_pct']:.1f} % of {row['tracks']} tracks "
              f"({row['wall_s']:.0f} s)", flush=True)
        # written after each range, so a stopped run keeps what it measured
        args.out.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
