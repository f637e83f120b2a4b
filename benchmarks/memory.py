"""Memory over a long training: the process RSS sampled at every rollout.

    python benchmarks/memory.py                    # default config, straight-3, 1.5 M steps
    python benchmarks/memory.py --steps 500000     # shorter

Trains through ``icarus.training.train`` (the same path as ``icarus train``:
metrics, TensorBoard/CSV logging, periodic checkpoints) into a temporary run
directory, with one extra callback that reads ``VmRSS`` from
``/proc/self/status`` at the end of every rollout. Writes
benchmarks/results/memory.json: the samples, RSS at start / after warm-up / at
the end, and the least-squares slope after warm-up in MiB per million steps.
Linux only (``/proc``). Not a test: run it on purpose (minutes).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

ROOT = Path(__file__).resolve().parents[1]


def rss_mib() -> float:
    """Resident set size of this process, MiB (VmRSS of /proc/self/status)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


class RSSSampler(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.samples: list[tuple[int, float, float]] = []  # (steps, seconds, MiB)
        self.t0 = time.time()

    def _on_training_start(self) -> None:
        self.samples.append((int(self.num_timesteps), time.time() - self.t0, rss_mib()))

    def _on_rollout_end(self) -> None:
        self.samples.append((int(self.num_timesteps), time.time() - self.t0, rss_mib()))

    def _on_step(self) -> bool:
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_500_000)
    parser.add_argument("--track", default="straight-3")
    parser.add_argument("--warmup", type=int, default=200_000,
                        help="steps after which the RSS should be flat (the slope starts here)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/memory.json")
    args = parser.parse_args()

    from icarus.bench import provenance
    from icarus.config import load_run_config
    from icarus.training import train

    config = load_run_config(None, track=args.track, steps=args.steps)
    origin = provenance("python benchmarks/memory.py " + " ".join(sys.argv[1:]))  # at the start
    rss_before_train = rss_mib()  # after the imports, before the env and the model
    sampler = RSSSampler()
    with tempfile.TemporaryDirectory(prefix="icarus-memory-") as tmp:
        t0 = time.time()
        train(config, Path(tmp) / "run", quiet=True, callbacks=[sampler])
        wall = time.time() - t0
    steps = np.array([s[0] for s in sampler.samples], dtype=float)
    rss = np.array([s[2] for s in sampler.samples])
    after = steps >= args.warmup
    slope = float(np.polyfit(steps[after] / 1e6, rss[after], 1)[0]) if after.sum() > 2 else None
    warm_idx = int(np.argmax(after)) if after.any() else len(rss) - 1
    result = {
        **origin,
        "track": args.track,
        "steps": int(steps[-1]),
        "num_envs": config.train.num_envs,
        "rollout": config.train.num_envs * config.train.n_steps,
        "checkpoint_every": config.train.checkpoint_every,
        "wall_time_s": round(wall, 1),
        "rss_mib": {
            "before_train": round(rss_before_train, 1),
            "start": round(float(rss[0]), 1),
            "after_warmup": round(float(rss[warm_idx]), 1),
            "warmup_steps": int(steps[warm_idx]),
            "end": round(float(rss[-1]), 1),
            "max": round(float(rss.max()), 1),
            "slope_after_warmup_per_million_steps": None if slope is None else round(slope, 2),
        },
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "processor": _cpu_name(),
        },
        "samples": [[s, round(t, 2), round(m, 1)] for s, t, m in sampler.samples],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    r = result["rss_mib"]
    print(f"RSS start {r['start']} MiB, after {r['warmup_steps']} steps {r['after_warmup']} MiB, "
          f"end {r['end']} MiB (max {r['max']}); slope "
          f"{r['slope_after_warmup_per_million_steps']} MiB per million steps; "
          f"{result['steps']} steps in {result['wall_time_s']} s -> {args.out}")


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


if __name__ == "__main__":
    main()
