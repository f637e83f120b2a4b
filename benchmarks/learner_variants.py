"""What each learner change buys: PPO end to end on the MuJoCo circle-8 env, one variant
per process (XLA's flags are fixed when JAX starts), rounds alternated A B C ... A B C.

    python benchmarks/learner_variants.py [--rounds 2] [--repeats 3]

Variants: SB3 PPO at 7e78d94's defaults (1 torch thread, float32, [256, 256]); SB3 at
today's sb3 defaults (2 threads, precision "auto"); SBX's own PPO, unchanged ([256, 256]);
the sbx learner serial at [256, 256] and at [128, 128]; the sbx learner as it ships
(overlapped update, [128, 128]). Each process builds its model, warms it up one rollout,
then times ``--repeats`` runs of two rollouts (256 drones x 64 steps each) and reports
the median. Writes benchmarks/results/learner-variants.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = {
    "sb3-7e78d94": {"learner": "sb3", "torch_threads": 1, "precision": "float32",
                    "net_arch": [256, 256]},
    "sb3-today": {"learner": "sb3", "net_arch": [256, 256]},
    "sbx-stock-256": {"learner": "sbx-stock", "net_arch": [256, 256]},
    "sbx-serial-256": {"learner": "sbx", "net_arch": [256, 256], "overlap_update": False},
    "sbx-serial-128": {"learner": "sbx", "net_arch": [128, 128], "overlap_update": False},
    "sbx-default": {},
}


def _measure(name: str, repeats: int) -> float:
    """In this process: the median env-steps/s of ``name``."""
    from stable_baselines3.common.vec_env import VecNormalize

    from icarus import make_env
    from icarus.config import TrainConfig
    from icarus.policies.sb3.vecenv import RaceVecEnv
    from icarus.training.threads import apply_thread_policy

    overrides = dict(VARIANTS[name])
    stock = overrides.get("learner") == "sbx-stock"
    if stock:
        overrides["learner"] = "sbx"
        overrides["overlap_update"] = False
    train = TrainConfig(**overrides)
    apply_thread_policy(train, train.learner)
    venv = VecNormalize(RaceVecEnv(make_env("mujoco", "circle-8", num_envs=train.num_envs,
                                            seed=0, random_start_gate=True)),
                        norm_obs=True, norm_reward=False)
    if stock:
        import flax.linen as nn
        import sbx

        model = sbx.PPO("MlpPolicy", venv, n_steps=train.n_steps, batch_size=train.batch_size,
                        n_epochs=train.n_epochs, learning_rate=train.learning_rate,
                        gamma=train.gamma, gae_lambda=train.gae_lambda, seed=0,
                        policy_kwargs={"net_arch": {"pi": train.net_arch,
                                                    "vf": train.net_arch},
                                       "activation_fn": nn.tanh,
                                       "log_std_init": train.log_std_init})
    else:
        from icarus.policies.learners import build_model

        model = build_model(venv, train)
    rollout = train.n_steps * train.num_envs
    model.learn(rollout)
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.learn(2 * rollout, reset_num_timesteps=False)
        rates.append(2 * rollout / (time.perf_counter() - start))
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--measure", choices=list(VARIANTS), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        print(json.dumps({"env_steps_per_s": _measure(args.measure, args.repeats)}))
        return
    from icarus.bench import _machine, provenance

    origin = provenance("python benchmarks/learner_variants.py " + " ".join(sys.argv[1:]))
    rates: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(args.rounds):
        for name in VARIANTS:
            env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
            out = subprocess.run([sys.executable, __file__, "--measure", name, "--repeats",
                                  str(args.repeats)], check=True, capture_output=True,
                                 text=True, env=env).stdout
            rates[name].append(json.loads(out.strip().splitlines()[-1])["env_steps_per_s"])
            print(f"{name:<16} {rates[name][-1]:>9,.0f} env-steps/s", flush=True)
    base = statistics.median(rates["sb3-7e78d94"])
    rows = [{"variant": name, **VARIANTS[name], "env_steps_per_s": statistics.median(v),
             "rounds": v, "vs_7e78d94": statistics.median(v) / base}
            for name, v in rates.items()]
    print("| variant | env-steps/s | vs 7e78d94 |\n| --- | --- | --- |")
    for row in rows:
        print(f"| {row['variant']} | {row['env_steps_per_s']:,.0f} | "
              f"{row['vs_7e78d94']:.2f}x |")
    path = ROOT / "benchmarks/results/learner-variants.json"
    path.write_text(json.dumps({**origin, "machine": _machine(), "rows": rows}, indent=2)
                    + "\n")


if __name__ == "__main__":
    main()
