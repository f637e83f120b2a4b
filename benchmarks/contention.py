"""Two trainings sharing the two cores: does a learner's thread policy collapse?

    python benchmarks/contention.py [--steps 500000] [--learners sbx sb3]

For each learner, trains the straight-3 recipe alone, then two copies at once (two
processes, seeds 0 and 1), each for --steps env steps, and records every run's env-steps/s
(its own step count over its own wall time, from the run's final state). ``sbx`` is the
default learner; ``sb3`` is stable-baselines3's PPO at its defaults (2 torch threads) with
the same default network. Writes benchmarks/results/contention.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _recipe(learner: str, steps: int, seed: int, folder: Path) -> Path:
    from icarus.files import write_toml

    train = {"track": "straight-3", "steps": steps, "seed": seed, "eval_episodes": 0,
             "learner": learner}
    path = folder / f"{learner}-seed{seed}.toml"
    path.write_text(write_toml({"train": train}))
    return path


def _rate(out: Path) -> float:
    state = json.loads((out / "final" / "state.json").read_text())
    return state["num_timesteps"] / state["wall_time"]


def _train_together(learner: str, steps: int, seeds: list[int], folder: Path) -> list[float]:
    outs, procs = [], []
    for seed in seeds:
        out = folder / f"{learner}-{len(seeds)}-seed{seed}"
        shutil.rmtree(out, ignore_errors=True)
        outs.append(out)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "icarus.cli", "train", "--config",
             str(_recipe(learner, steps, seed, folder)), "--out", str(out), "--quiet"]))
    for proc in procs:
        if proc.wait() != 0:
            raise SystemExit(f"a {learner} training failed (exit {proc.returncode})")
    return [_rate(out) for out in outs]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=500_000)
    parser.add_argument("--learners", nargs="+", default=["sbx", "sb3"])
    args = parser.parse_args()
    from icarus.bench import _machine, provenance

    origin = provenance("python benchmarks/contention.py " + " ".join(sys.argv[1:]))
    folder = ROOT / "runs" / "contention"
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for learner in args.learners:
        alone = _train_together(learner, args.steps, [0], folder)
        both = _train_together(learner, args.steps, [0, 1], folder)
        rows.append({"learner": learner, "alone_env_steps_per_s": alone[0],
                     "shared_env_steps_per_s": both, "shared_total": sum(both),
                     "shared_vs_alone": sum(both) / alone[0]})
        print(f"{learner}: alone {alone[0]:,.0f}; two at once "
              f"{' + '.join(f'{r:,.0f}' for r in both)} = {sum(both):,.0f} env-steps/s "
              f"({sum(both) / alone[0]:.2f}x the one alone)", flush=True)
    path = ROOT / "benchmarks/results/contention.json"
    path.write_text(json.dumps({**origin, "machine": _machine(), "steps": args.steps,
                                "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
