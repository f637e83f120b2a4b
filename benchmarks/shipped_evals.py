"""Fly every shipped pilot a few episodes and write their eval reports as one JSON.

The file it writes (tests/data/shipped-evals.json) is the reference of
tests/test_shipped_unchanged.py: a change that must not alter behaviour (a refactor)
leaves every report number for number the same. Regenerate it only when a change is
meant to alter flights, and say so in the commit:

    python benchmarks/shipped_evals.py --out tests/data/shipped-evals.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from typer.testing import CliRunner

# the deployable pilots read the camera model; the generalist flies generated tracks
EPISODES = 3
GENERATED_COUNT = 3
SEED = 0


def eval_args(name: str, meta: dict) -> list[str]:
    """The `icarus eval` arguments that fly pilot ``name`` as the reference does."""
    args = ["eval", "--policy", name, "--seed", str(SEED), "--quiet"]
    if meta.get("track") == "generated":
        return args + ["--tracks", "generated", "--count", str(GENERATED_COUNT),
                       "--seed", str(1_000_000)]
    return args + ["--episodes", str(EPISODES)]


def shipped_reports() -> dict[str, dict]:
    from icarus.cli import app
    from icarus.policies.loader import SHIPPED_PILOTS, pilot_file_meta

    reports = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in SHIPPED_PILOTS:
            out = Path(tmp) / f"{name}.json"
            args = eval_args(name, pilot_file_meta(name)) + ["--json", str(out)]
            result = CliRunner().invoke(app, args, catch_exceptions=False)
            if result.exit_code != 0:
                raise SystemExit(f"{name}: icarus {' '.join(args)} failed:\n{result.output}")
            report = json.loads(out.read_text())
            reports[name] = {"args": args[:-2], "metrics": report["metrics"],
                             "episodes": report["episodes"]}
    return reports


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    args.out.write_text(json.dumps(shipped_reports(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
