"""The transfer benchmark: a pilot trained on MuJoCo, flown on MuJoCo, PyBullet and crazyflow.

    python benchmarks/transfer.py RUN_DIR [RUN_DIR ...] [--episodes 100] [--seeds 100 200]
                                  [--backend-option BACKEND KEY=VALUE ...]

Each run directory is a pilot of `icarus train` (for example with
configs/crazyflow-straight3.toml). It is flown without randomization, from the
track's start pose (a whole course: one lap of circle-8, whatever start gates
the training drew), with the run's episode time, on every backend with the
run's drone: on MuJoCo and PyBullet that drone is the physics; on crazyflow,
which flies its own airframe, it is the label that turns the pilot's actions
into commands, as in training. 100 episodes on each evaluation seed. Writes
benchmarks/results/transfer-<run name>.json and prints a Markdown row per
backend.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--backends", nargs="+", default=["mujoco", "pybullet", "crazyflow"])
    parser.add_argument("--backend-option", nargs=2, action="append", default=[],
                        metavar=("BACKEND", "KEY=VALUE"),
                        help="an option of one backend (repeatable), merged over the run's "
                             "[env] backend_options when that backend flies")
    args = parser.parse_args()
    from icarus.cli.options import parse_backend_options

    given: dict[str, list[str]] = {}
    for name, pair in args.backend_option:
        given.setdefault(name, []).append(pair)
    options = {name: parse_backend_options(pairs) for name, pairs in given.items()}

    from icarus import make_env
    from icarus.bench import provenance
    from icarus.evaluation import evaluate, summarize
    from icarus.files import read_toml
    from icarus.policies.loader import load_policy

    origin = provenance("python benchmarks/transfer.py " + " ".join(sys.argv[1:]))
    for run in args.runs:
        config = read_toml(run / "config.toml", "run config")
        env_table = dict(config["env"])
        env_table["randomize"] = {}
        env_table["random_start_gate"] = False
        env_table["start_trajectory"] = None
        track = config["train"]["track"]
        rows = {}
        for backend in args.backends:
            table = dict(env_table)
            if backend in options:
                table["backend_options"] = {**table.get("backend_options", {}),
                                            **options[backend]}
            for seed in args.seeds:
                results = evaluate(
                    lambda n, backend=backend, seed=seed, track=track, table=table: make_env(
                        backend, track, num_envs=n, seed=seed, config=table),
                    lambda env, run=run: load_policy(str(run), env, warn=lambda m: None),
                    episodes=args.episodes, seed=seed)
                report = summarize(results, {"backend": backend, "seed": seed})
                rows.setdefault(backend, {})[seed] = report["metrics"]
            m = rows[backend]
            cells = " / ".join(f"{m[s]['success_rate_pct']:.0f} %" for s in args.seeds)
            laps = " / ".join("-" if m[s]["avg_lap_time"] is None else
                              f"{m[s]['avg_lap_time']:.3f} s" for s in args.seeds)
            gates = " / ".join(f"{m[s]['avg_gates_passed']:.2f}" for s in args.seeds)
            print(f"| {run.name} | {backend} | {cells} | {gates} | {laps} |", flush=True)
        out = ROOT / "benchmarks" / "results" / f"transfer-{run.name}.json"
        out.write_text(json.dumps({**origin, "run": str(run), "track": track,
                                   "episodes": args.episodes, "results": rows},
                                  indent=2, default=str) + "\n")


if __name__ == "__main__":
    main()
