"""The cost of a track per env: env-step time at 256 drones, one track vs a track per env.

    python benchmarks/track_cost.py [--steps 300]

Random actions around hover on MuJoCo, 256 envs, 500/50 Hz: straight-3 for every env;
1,000 different generated tracks (a ``TrackList``, so no generation in the loop) with
race39 and with the gate-frame observation; and generated tracks drawn every episode
(``GeneratedTracks``, generation and cache included). All in one process, one after the
other, so the ratios hold when other jobs share the cores. Prints a Markdown table and
writes benchmarks/results/track_cost.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _time(env, steps: int) -> float:
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    hover = np.zeros((env.num_envs, 4), np.float32)
    hover[:, 0] = env.drone.hover_action

    def act():
        return np.clip(hover + rng.normal(0, 0.3, hover.shape), -1, 1).astype(np.float32)

    for _ in range(30):
        env.step(act())
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(act())
    return (time.perf_counter() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    from icarus import make_env
    from icarus.bench import provenance
    from icarus.tracks.generator import generated_tracks
    from icarus.tracks.source import GeneratedTracks, TrackList

    tracks = TrackList(generated_tracks(None, 1_000_000, 1000))
    cases = [
        ("straight-3, every env", "straight-3", {}),
        ("1,000 generated tracks (list), race39", tracks, {"episode_time": 60.0}),
        ("1,000 generated tracks (list), gate_frame", tracks,
         {"episode_time": 60.0, "observation": "gate_frame"}),
        ("generated every episode (20k seeds, 5 levels), gate_frame",
         GeneratedTracks(levels=5), {"episode_time": 60.0, "observation": "gate_frame"}),
    ]
    rows = []
    print("| case | ms per env step (256 drones) | env-steps/s | vs straight-3 |")
    print("| --- | --- | --- | --- |")
    for name, track, extra in cases:
        env = make_env("mujoco", track, num_envs=256, seed=0, **extra)
        dt = _time(env, args.steps)
        env.close()
        rows.append({"case": name, "ms_per_step": dt * 1e3, "env_steps_per_s": 256 / dt})
        print(f"| {name} | {dt * 1e3:.2f} | {256 / dt:,.0f} | "
              f"{dt * 1e3 / rows[0]['ms_per_step']:.2f}x |", flush=True)
    out = ROOT / "benchmarks/results/track_cost.json"
    out.write_text(json.dumps({**provenance("python benchmarks/track_cost.py "
                                            + " ".join(sys.argv[1:])), "rows": rows},
                              indent=2) + "\n")


if __name__ == "__main__":
    main()
