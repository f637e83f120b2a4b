"""Learning benchmarks: train with a recipe, evaluate on several seeds, plot the curve.

    python benchmarks/learning.py hover        # 100/100 hover episodes within 2 min
    python benchmarks/learning.py straight3    # >= 95 % success within 10 min
    python benchmarks/learning.py circle8      # >= 3.7 gates per 8 s episode (looped circle)
    python benchmarks/learning.py circle8-1lap # the same on the one-lap built-in circle-8
    python benchmarks/learning.py curriculum   # 3 -> 5 -> 10 gates at >= 80 %

Each writes runs/bench-NAME-seedS/ (the run), docs/img/learning-NAME.png (the
curve) and benchmarks/results/NAME.json (command, seed, steps, wall time, figures);
training seeds other than 0 add -seedS to both names.
Figures go into docs/results.md by hand, with the command that made them.
These are not tests: run them on purpose (they take minutes).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BENCHMARKS = {
    # name: (config file, steps, eval seeds)
    "hover": ("configs/hover.toml", 600_000),
    "straight3": ("configs/straight3.toml", 1_000_000),
    "circle8": ("configs/circle8.toml", 5_000_000),
    "circle8-1lap": ("configs/circle8-1lap.toml", 5_000_000),
    "curriculum": ("configs/curriculum.toml", 6_000_000),
}


def plot_curve(tb_dir: Path, out: Path, title: str) -> None:
    """success rate, gates passed and episode return against steps, as one small PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from icarus.plotting import read_scalars

    scalars = read_scalars(tb_dir)

    def series(key: str):
        xs, ys = scalars.get(key, ([], []))
        return [x / 1e6 for x in xs], list(ys)

    fig, axes = plt.subplots(1, 3, figsize=(10, 2.8), dpi=80)
    for ax, key, label in zip(
        axes,
        ("race/success_rate", "race/gates_passed_mean", "rollout/ep_rew_mean"),
        ("success rate (training episodes)", "gates passed / episode", "episode return"),
        strict=True,
    ):
        ax.plot(*series(key), lw=1.2)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("M steps", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    stage_x, stage_y = series("curriculum/stage")
    if stage_y and max(stage_y) > 0:
        ax2 = axes[0].twinx()
        ax2.step(stage_x, stage_y, color="tab:red", lw=1, where="post")
        ax2.set_ylabel("stage", fontsize=8, color="tab:red")
        ax2.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("name", choices=sorted(BENCHMARKS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--backend", default="mujoco")
    parser.add_argument("--eval-seeds", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--eval-only", action="store_true",
                        help="Evaluate and plot the finished run in --out (no training).")
    args = parser.parse_args()

    from icarus.bench import provenance
    from icarus.config import load_run_config
    from icarus.training import evaluate_run, load_resume_config, train

    config_file, steps = BENCHMARKS[args.name]
    steps = args.steps or steps
    backend = "" if args.backend == "mujoco" else f"-{args.backend}"
    out = args.out or ROOT / "runs" / f"bench-{args.name}{backend}-seed{args.seed}"
    config = load_run_config(ROOT / config_file, steps=steps, seed=args.seed,
                             backend=args.backend, eval_episodes=0)
    command = (f"python benchmarks/learning.py {args.name} --seed {args.seed} --steps {steps}"
               f" --backend {args.backend}")
    origin = provenance(command)  # the code as it is when the run starts
    t0 = time.time()
    if args.eval_only:  # a finished run: resume finds final/ and trains 0 more steps
        config = load_resume_config(out, None, eval_episodes=0)
        run = train(config, out, resume=True, quiet=True)
    else:
        run = train(config, out, quiet=False)
    train_wall = time.time() - t0
    evals = {}
    for seed in args.eval_seeds:
        report = evaluate_run(run, args.episodes, seed=seed)
        evals[seed] = report["metrics"] | {"track": report["track"]}
        m = report["metrics"]
        print(f"eval seed {seed}: success {m['success_rate_pct']:.1f} %, gates/episode "
              f"{m['avg_gates_passed']:.2f}, crash {m['crash_rate_pct']:.1f} %")
    suffix = backend + ("" if args.seed == 0 else f"-seed{args.seed}")
    plot_curve(out / "tb",
               ROOT / "docs" / "img" / f"learning-{args.name}{suffix}.png",
               f"{args.name}: {config.train.track}, seed {args.seed}, {args.backend}")
    result = {
        "benchmark": args.name,
        **origin,
        "config": config_file,
        "seed": args.seed,
        "steps": int(run.model.num_timesteps),
        "train_wall_time_s": round(run.wall_time, 1),
        "total_wall_time_s": None if args.eval_only else round(train_wall, 1),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPUs",
        "curriculum": run.curriculum.state_dict() if run.curriculum else None,
        "eval_episodes": args.episodes,
        "eval": evals,
    }
    path = ROOT / "benchmarks" / "results" / f"{args.name}{suffix}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2, default=str) + "\n")
    print(f"written {path}")


if __name__ == "__main__":
    main()
