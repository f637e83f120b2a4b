"""Time (and, under a profiler, break down) one batched env's step.

    python benchmarks/profile_step.py [NUM_ENVS] [BACKEND]
    pyinstrument benchmarks/profile_step.py 256 mujoco

Near-hover actions with small random rates on circle-8 with random start
gates, default rates (500 Hz physics, 50 Hz control); 20 warm-up steps, then
300 timed steps. Prints env-steps/s and milliseconds per step.
"""

import sys
import time

import numpy as np

import icarus


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 256
    backend = sys.argv[2] if len(sys.argv) > 2 else "mujoco"
    env = icarus.make_env(backend, "circle-8", num_envs=n, seed=0, random_start_gate=True)
    env.reset()
    rng = np.random.default_rng(0)
    actions = np.tile([env.drone.hover_action, 0, 0, 0], (n, 1)).astype(np.float32)
    actions += rng.uniform(-0.05, 0.05, actions.shape).astype(np.float32)
    for _ in range(20):
        env.step(actions)
    steps = 300
    start = time.perf_counter()
    for _ in range(steps):
        env.step(actions)
    elapsed = time.perf_counter() - start
    print(f"{backend} {n} envs: {steps * n / elapsed:,.0f} env-steps/s, "
          f"{1000 * elapsed / steps:.3f} ms per step")


if __name__ == "__main__":
    main()
