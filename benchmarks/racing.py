"""The racing benchmark: laps against the time-optimal lap on competition-like courses.

    python benchmarks/racing.py [--courses split-s circle-8 grandprix-17] \
        [--drones racer aigp] [--pilot COURSE:DRONE:POLICY ...] [--episodes 100] \
        [--seeds 100 200]

For each course and drone: the optimal lap (`icarus optimal`, quadrotor model), the
scripted pilot's lap, and each learned pilot given with --pilot (a run directory or a
shipped pilot name, flown with its own env config), each with its ratio to the optimum
and its success over --episodes episodes on each eval seed. A learned pilot flies with
its own episode time (its observation has the time fraction), the scripted pilot gets
90 s (it needs about 56 s on grandprix-17). Writes
benchmarks/results/racing.json and prints the Markdown table of docs/results.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _fly(course: str, drone: str, policy: str, episodes: int, seed: int) -> dict:
    from icarus import make_env
    from icarus.evaluation import evaluate, summarize
    from icarus.evaluation.plan import env_config_from
    from icarus.policies.loader import load_policy, run_env_table

    run_env = run_env_table(policy)
    # every pilot flies the row's nominal drone from the track's start pose (a lap is timed
    # from there; a learned pilot's training may have started at random gates), a learned
    # one with its own episode time (the observation's time fraction depends on it), the
    # scripted one with 90 s
    env = run_env[0] if run_env else {}
    config = env_config_from(None, env, drone=drone,
                             episode_time=None if "episode_time" in env else 90.0,
                             randomize={}, random_start_gate=False)
    results = evaluate(lambda n: make_env("mujoco", course, num_envs=n, seed=seed,
                                          config=config),
                       lambda env: load_policy(policy, env, warn=lambda m: None),
                       episodes=episodes, seed=seed)
    return summarize(results, {"policy": policy, "seed": seed})["metrics"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--courses", nargs="+", default=["split-s", "circle-8", "grandprix-17"])
    parser.add_argument("--drones", nargs="+", default=["racer", "aigp"])
    parser.add_argument("--pilot", action="append", default=[],
                        help="COURSE:DRONE:POLICY, a learned pilot for that row")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/racing.json")
    args = parser.parse_args()

    from icarus.bench import provenance
    from icarus.optimal import plan

    origin = provenance("python benchmarks/racing.py " + " ".join(sys.argv[1:]))
    learned: dict[tuple[str, str], str] = {}
    for spec in args.pilot:
        course, drone, policy = spec.split(":", 2)
        learned[(course, drone)] = policy
    rows = []
    print("| course | drone | optimal (s) | solve (s) | pilot | success | lap (s) | "
          "lap / optimal |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for course in args.courses:
        for drone in args.drones:
            best = plan(course, drone)
            row = {"course": course, "drone": drone, "optimal": best.report(), "pilots": {}}
            pilots = ["scripted"] + ([learned[(course, drone)]]
                                     if (course, drone) in learned else [])
            for policy in pilots:
                per_seed = {s: _fly(course, drone, policy, args.episodes, s)
                            for s in args.seeds}
                row["pilots"][policy] = per_seed
                success = " / ".join(f"{m['success_rate_pct']:.0f} %"
                                     for m in per_seed.values())
                laps = [m["avg_lap_time"] for m in per_seed.values()]
                lap_txt = " / ".join("-" if v is None else f"{v:.2f}" for v in laps)
                ratio = " / ".join("-" if v is None else f"{v / best.lap_time:.2f}"
                                   for v in laps)
                print(f"| {course} | {drone} | {best.lap_time:.3f} | {best.solve_time:.1f} | "
                      f"{policy} | {success} | {lap_txt} | {ratio} |", flush=True)
            rows.append(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**origin, "episodes": args.episodes, "seeds": args.seeds,
                                    "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
