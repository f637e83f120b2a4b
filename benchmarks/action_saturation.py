"""How often a trained pilot's mean action sits past the action bound.

    python benchmarks/action_saturation.py POLICY [--count 64] [--seed 1000000] [--steps 300]

Flies POLICY (a shipped name or a pilot file, weights-only) from the start of ``--count``
generated tracks (seeds from ``--seed``, held out from training) with the env settings the
pilot records, for ``--steps`` control steps, and reports per action axis (thrust, roll,
pitch, yaw rate) the share of steps whose mean action is past +1 or -1 and its 5th / 95th
percentiles, and the drones' mean speed. A mean past the bound with a small exploration
std is a state where every PPO sample clips alike, so training cannot move it
(``[train] action_bound_cost``, docs/training.md). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

AXES = ("thrust", "roll_rate", "pitch_rate", "yaw_rate")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("policy")
    parser.add_argument("--count", type=int, default=64)
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()

    import icarus
    from icarus.errors import IcarusUserError
    from icarus.policies.loader import load_policy, run_env_table
    from icarus.tracks.source import GeneratedTracks

    try:
        if args.count < 1 or args.steps < 1:
            raise IcarusUserError(f"--count {args.count} / --steps {args.steps}: give >= 1")
        found = run_env_table(args.policy)
        settings = dict(found[0]) if found else {}
        env = icarus.make_env("mujoco", GeneratedTracks(seeds=(args.seed, args.seed + args.count)),
                              num_envs=args.count, seed=args.seed, random_start_gate=False,
                              **{k: v for k, v in settings.items()
                                 if k in ("observation", "episode_time", "drone")})
        pilot = load_policy(args.policy, env)
        if not hasattr(pilot, "raw_action"):
            raise IcarusUserError(f"{args.policy}: not a weights-only pilot file (.npz)")
    except IcarusUserError as exc:
        sys.exit(f"error: {exc}")
    obs, _ = env.reset(seed=args.seed)
    actions, speeds = [], []
    for _ in range(args.steps):
        raw = pilot.raw_action(obs)
        actions.append(raw)
        if "velocity" in env.obs_layout:  # every 39-D layout: a rotation of the world's
            speeds.append(np.linalg.norm(obs[:, env.obs_layout["velocity"]], axis=1))
        obs, _, term, trunc, _ = env.step(np.clip(raw, -1, 1).astype(np.float32))
        done = term | trunc
        if done.any():
            pilot.reset(np.flatnonzero(done))
    a = np.concatenate(actions)
    report = {
        "policy": args.policy, "tracks": [args.seed, args.seed + args.count],
        "steps": args.steps,
        "mean_speed": float(np.mean(np.concatenate(speeds))) if speeds else None,
        "axes": {name: {"above_1": float(np.mean(a[:, i] > 1)),
                        "below_-1": float(np.mean(a[:, i] < -1)),
                        "p5": float(np.percentile(a[:, i], 5)),
                        "p95": float(np.percentile(a[:, i], 95))}
                 for i, name in enumerate(AXES)},
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
