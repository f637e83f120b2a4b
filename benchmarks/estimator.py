"""The estimator along the shipped course pilots' laps, and those pilots flying on it.

    python benchmarks/estimator.py --episodes 100 --out benchmarks/results/estimator.json

For each course (circle-8, split-s, grandprix-17) and its shipped racer pilot, with the
camera model at 1 px corner noise and 5 % dropouts (30 fps, no latency, the defaults of
[env.estimator]):

1. ``alongside``: the pilot flies on the truth and the filter runs beside it, scored at
   every control step (``metrics.estimator``: RMS and p95 of position, velocity and
   attitude errors, the share of steps whose latest frame had a usable gate);
2. ``truth`` and ``estimate``: the same pilot flying on the truth and on the estimate
   (``[env] state_source = "estimate"``), ``--episodes`` episodes from the track's start for
   each seed of ``--seeds``: success, lap time, and the lap ratio estimate / truth.

All flights use the gate geometry the pilots were trained in (a point drone through flat
gates: ``[env] gate_depth = 0`` and a 1 mm collision radius), because the shipped course
pilots crash on the newer 0.26 m deep gates with the drone's 0.15 m radius even on the
truth (benchmarks/results/pilots.json); ``--geometry current`` flies that instead.
The file records the code's provenance (``icarus.bench.provenance``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

COURSES = {"circle-8": "circle-8-racer", "split-s": "split-s-racer",
           "grandprix-17": "grandprix-17-racer"}
CAMERA = {"pixel_noise": 1.0, "dropout": 0.05}
KEPT = ("success_rate_pct", "crash_rate_pct", "avg_lap_time", "gates_completed_pct",
        "crash_causes")


def env_config(pilot: str, geometry: str, state_source: str):
    """The pilot's own env settings with the benchmark's camera, geometry and source."""
    import tempfile

    import tomli_w

    from icarus.drone import PRESETS
    from icarus.evaluation import plan_eval

    env: dict = {"camera": CAMERA, "state_source": state_source}
    if geometry == "trained":
        drone = PRESETS["racer"].model_dump(exclude_none=True)
        drone["collision_radius"] = 0.001
        env |= {"gate_depth": 0.0, "drone": drone}
    with tempfile.NamedTemporaryFile("wb", suffix=".toml", delete=False) as f:
        f.write(tomli_w.dumps({"env": env}).encode())
    plan = plan_eval(pilot, "mujoco", None, 1, 0, Path(f.name))
    Path(f.name).unlink()
    return plan.track, plan.env_config


def fly(pilot: str, geometry: str, state_source: str, episodes: int, seed: int,
        alongside: bool = False) -> dict:
    """One evaluation's report metrics; ``alongside``: the filter runs beside a pilot on
    the truth."""
    import icarus
    from icarus.estimation.observer import EstimatingObserver
    from icarus.evaluation import evaluate, summarize
    from icarus.policies.loader import load_policy

    track, config = env_config(pilot, geometry, state_source)

    def make(n: int):
        env = icarus.make_env("mujoco", track, num_envs=n, seed=seed, config=config)
        if alongside:
            env.observer = EstimatingObserver(env.observer, config, n, env.max_steps,
                                              shadow=True)
        return env

    results = evaluate(make, lambda env: load_policy(pilot, env, False, lambda m: None,
                                                     False), episodes=episodes, seed=seed)
    metrics = summarize(results, {})["metrics"]
    out = {k: metrics[k] for k in KEPT}
    if "estimator" in metrics:
        out["estimator"] = metrics["estimator"]
    return out


def course(name: str, pilot: str, episodes: int, seeds: list[int], geometry: str) -> dict:
    row: dict = {"pilot": pilot, "seeds": {}}
    for seed in seeds:
        truth = fly(pilot, geometry, "truth", episodes, seed, alongside=True)
        est = fly(pilot, geometry, "estimate", episodes, seed)
        lap_t, lap_e = truth["avg_lap_time"], est["avg_lap_time"]
        row["seeds"][str(seed)] = {
            "alongside": truth.pop("estimator"), "truth": truth, "estimate": est,
            "lap_ratio": lap_e / lap_t if lap_t and lap_e else None}
        print(f"{name} seed {seed}: truth {truth['success_rate_pct']:.0f} %, estimate "
              f"{est['success_rate_pct']:.0f} %, position RMS alongside "
              f"{row['seeds'][str(seed)]['alongside']['position_rms_m']:.3f} m", flush=True)
    s = row["seeds"]
    row["estimate_success_pct"] = sum(v["estimate"]["success_rate_pct"] for v in s.values()
                                      ) / len(s)
    row["truth_success_pct"] = sum(v["truth"]["success_rate_pct"] for v in s.values()) / len(s)
    ratios = [v["lap_ratio"] for v in s.values() if v["lap_ratio"] is not None]
    row["lap_ratio"] = sum(ratios) / len(ratios) if ratios else None
    first = s[str(seeds[0])]["alongside"]
    row["alongside"] = {k: first[k] for k in ("position_rms_m", "position_p95_m",
                                               "velocity_rms_mps", "velocity_p95_mps",
                                               "attitude_rms_deg", "attitude_p95_deg",
                                               "gate_in_view_share")}
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--geometry", choices=("trained", "current"), default="trained")
    parser.add_argument("--courses", nargs="+", default=list(COURSES), choices=list(COURSES))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/estimator.json"))
    args = parser.parse_args(argv)
    from icarus.bench import provenance

    start = time.time()
    data = {**provenance("python benchmarks/estimator.py " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))),
        "camera": CAMERA, "geometry": args.geometry, "episodes": args.episodes,
        "seeds": args.seeds, "courses": {}}
    for name in args.courses:
        data["courses"][name] = course(name, COURSES[name], args.episodes, args.seeds,
                                       args.geometry)
    data["wall_s"] = round(time.time() - start, 1)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(data, indent=2) + "\n")
    print(f"written {args.out} in {data['wall_s']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
