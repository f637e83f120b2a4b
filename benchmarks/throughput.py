"""Training throughput at equal learning: today's defaults against the previous ones.

    python benchmarks/throughput.py [--seeds 0 1] [--steps 1000000]

Trains the straight-3 recipe (configs/straight3.toml) for --steps env steps on each
seed twice, one after the other in this process: with the previous defaults (1 torch
thread, float32) and with today's (``TrainConfig()``: 2 threads, precision "auto", so
bfloat16 on a CPU with native support). Each run is evaluated on 100 episodes of two
eval seeds. Prints the Markdown table of docs/results.md ("Training throughput") and
writes benchmarks/results/throughput.json (command, commit, machine, per run: wall time
of training, env-steps/s, success and gates).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--eval-seeds", type=int, nargs="+", default=[100, 200])
    args = parser.parse_args()

    from icarus import make_env
    from icarus.bench import _machine, provenance
    from icarus.config import TrainConfig, load_run_config
    from icarus.evaluation import evaluate, summarize
    from icarus.policies.pilots import NumpyPilot
    from icarus.policies.sb3.ppo import resolve_precision
    from icarus.training import train

    origin = provenance("python benchmarks/throughput.py " + " ".join(sys.argv[1:]))
    today = TrainConfig()
    variants = {"previous": {"torch_threads": 1, "precision": "float32"},
                "today": {"torch_threads": today.torch_threads, "precision": today.precision}}
    rows = []
    print("| defaults | torch threads | precision | seed | train wall (s) | env-steps/s | "
          "success (eval seeds) | gates completed |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for seed in args.seeds:
        for name, overrides in variants.items():
            config = load_run_config(ROOT / "configs/straight3.toml", steps=args.steps,
                                     seed=seed, eval_episodes=0)
            config = config.model_copy(update={"train": config.train.model_copy(
                update=overrides)})
            out = ROOT / "runs" / f"throughput-{name}-seed{seed}"
            t0 = time.perf_counter()
            run = train(config, out, quiet=True)
            wall = time.perf_counter() - t0
            evals = {}
            for es in args.eval_seeds:
                results = evaluate(
                    lambda n, es=es, env_config=config.env: make_env(
                        "mujoco", "straight-3", num_envs=n, seed=es, config=env_config),
                    lambda env, pilot=out / "pilot.npz": NumpyPilot(pilot), 100, seed=es)
                evals[es] = summarize(results, {})["metrics"]
            row = {"defaults": name, "seed": seed, **overrides,
                   "precision_used": resolve_precision(overrides["precision"]),
                   "steps": int(run.model.num_timesteps), "train_wall_s": wall,
                   "env_steps_per_s": run.model.num_timesteps / wall,
                   "eval": {str(k): v for k, v in evals.items()}}
            rows.append(row)
            success = " / ".join(f"{m['success_rate_pct']:.0f} %" for m in evals.values())
            gates = " / ".join(f"{m['gates_completed_pct']:.0f} %" for m in evals.values())
            print(f"| {name} | {overrides['torch_threads']} | {row['precision_used']} | {seed} "
                  f"| {wall:.0f} | {row['env_steps_per_s']:,.0f} | {success} | {gates} |",
                  flush=True)
    out = ROOT / "benchmarks/results/throughput.json"
    out.write_text(json.dumps({**origin, "machine": _machine(), "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
