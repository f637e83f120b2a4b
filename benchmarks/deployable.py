"""Pilots without pose against their state-based teachers (issue 15).

    python benchmarks/deployable.py --pair COURSE:TEACHER:STUDENT [--pair ...] \
        [--episodes 100] [--seeds 100 200] [--frames-episodes 0]

For each pair: the teacher (a state-based pilot: the true state and the gate map) and the
student (a pilot of the deployable observation: IMU, race status and camera gate corners)
fly COURSE from its start pose, each with its own env config (episode time, drone, the
student's camera with its noise and dropouts), no randomization, --episodes episodes on
each eval seed: success, lap time, and the student's lap over the teacher's. With
--frames-episodes N the student also flies N episodes per seed with its gate corners
detected in rendered JPEG frames (``[env.camera] source = "frames"``, about 40 ms a
frame). Writes benchmarks/results/deployable.json and prints the table of docs/results.md.
Target (issue 15): success >= 90 % and lap <= 1.15x the teacher's on each course.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fly(course: str, policy: str, episodes: int, seed: int, frames: bool = False) -> dict:
    from icarus import make_env
    from icarus.evaluation import env_config_from, evaluate, summarize
    from icarus.policies.loader import load_policy, run_env_table

    run_env = run_env_table(policy)
    env = {k: v for k, v in (run_env[0] if run_env else {}).items()
           if k != "start_trajectory"}
    config = env_config_from(None, env, randomize={}, random_start_gate=False)
    if frames:
        config = config.model_copy(update={"camera": config.camera.model_copy(
            update={"source": "frames"})})
    t0 = time.time()
    results = evaluate(lambda n: make_env("mujoco", course, num_envs=n, seed=seed,
                                          config=config),
                       lambda env: load_policy(policy, env, warn=lambda m: None),
                       episodes=episodes, seed=seed, max_batch=16 if frames else 256)
    metrics = summarize(results, {"policy": policy, "seed": seed})["metrics"]
    metrics["wall_s"] = round(time.time() - t0, 1)
    return metrics


def _cell(m: dict) -> str:
    return f"{m['success_rate_pct']:.0f} %"


def _lap(m: dict) -> str:
    return "-" if m["avg_lap_time"] is None else f"{m['avg_lap_time']:.3f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pair", action="append", required=True,
                        help="COURSE:TEACHER:STUDENT (shipped names, run directories or files)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[100, 200])
    parser.add_argument("--frames-episodes", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/deployable.json")
    args = parser.parse_args()

    from icarus.bench import provenance

    origin = provenance("python benchmarks/deployable.py " + " ".join(sys.argv[1:]))
    rows = []
    print("| course | pilot | observation | success (seed " + " / ".join(map(str, args.seeds))
          + ") | lap (s) | lap / teacher's |")
    print("| --- | --- | --- | --- | --- | --- |")
    for spec in args.pair:
        try:
            course, teacher, student = spec.split(":", 2)
        except ValueError:
            parser.error(f"--pair {spec!r}: give COURSE:TEACHER:STUDENT")
        row = {"course": course, "teacher": teacher, "student": student,
               "teacher_metrics": {s: fly(course, teacher, args.episodes, s) for s in args.seeds},
               "student_metrics": {s: fly(course, student, args.episodes, s) for s in args.seeds}}
        if args.frames_episodes:
            row["student_frames_metrics"] = {
                s: fly(course, student, args.frames_episodes, s, frames=True) for s in args.seeds}
        rows.append(row)
        for who, key, obs in (("teacher", "teacher_metrics", "state"),
                              ("student", "student_metrics", "deployable"),
                              ("student, from frames", "student_frames_metrics",
                               "deployable, rendered frames")):
            if key not in row:
                continue
            per = row[key]
            ratios = []
            for s in args.seeds:
                lap, ref = per[s]["avg_lap_time"], row["teacher_metrics"][s]["avg_lap_time"]
                if lap is not None and ref is not None:
                    ratios.append(lap / ref)
            row.setdefault("lap_ratio", {})[key] = ratios
            name = teacher if who == "teacher" else student
            print(f"| {course} | {who} `{name}` | {obs} | "
                  + " / ".join(_cell(per[s]) for s in args.seeds) + " | "
                  + " / ".join(_lap(per[s]) for s in args.seeds) + " | "
                  + ("-" if who == "teacher" else
                     (" / ".join(f"{r:.2f}x" for r in ratios) if ratios else "-")) + " |")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**origin, "rows": rows}, indent=2) + "\n")
    print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main()
