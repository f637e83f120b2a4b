"""Throughput benchmarks behind `icarus bench`.

Each figure is env-steps per second (one env-step = one control period of
one drone), warm-up excluded, the median of several timed repeats. Modes:

- ``batched``: one env instance flying ``num_envs`` drones (the design);
- ``per_env``: ``num_envs`` single-drone instances of the same backend,
  stepped one after the other in Python (what a per-env simulator costs).

The SB3 figure is PPO end to end (rollouts and updates) on the MuJoCo env
and on a null env with the same spaces that costs nothing, with the
training defaults; their ratio is the share of the learner's time the env
leaves it.
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from .drone import AIGP, RACER, DroneParams
from .learner_bench import NullVecEnv

NUM_ENVS = (1, 16, 64, 256)
RATES = ((500, 50), (240, 30))  # (physics_hz, control_hz): defaults, gym-pybullet-drones'


def _machine() -> dict[str, Any]:

    import mujoco
    import stable_baselines3
    import torch

    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
    }


def provenance(command: str | None = None, root: str | None = None) -> dict[str, Any]:
    """The command line (default: this ``icarus`` invocation) and the code of a measurement.

    ``commit`` is the short hash of HEAD; ``clean`` says whether the tracked code matched it
    (the benchmark outputs under benchmarks/results/ and docs/img/, and docs/results.md, do
    not count). A result measured on uncommitted code is written with ``clean: false`` and a
    warning on stderr: nothing in docs/ may cite it (``tests/test_figures.py`` refuses), so
    re-run it on a committed tree before quoting it. ``root``: the repository (default:
    the one this package is in)."""
    import shlex
    import subprocess
    import sys

    if command is None:
        command = "icarus " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if root is None:
        root = os.path.join(os.path.dirname(__file__), "..")
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10, cwd=root)
        # only code counts: the benchmarks' own outputs are tracked files too
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":!benchmarks/results", ":!docs/img", ":!docs/results.md"],
                               capture_output=True, text=True, timeout=10, cwd=root)
        commit = head.stdout.strip() if head.returncode == 0 else ""
        clean = bool(commit) and dirty.returncode == 0 and not dirty.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit, clean = "", False
    if not clean:
        print("warning: the code differs from a commit (or git is unavailable): this result "
              "is marked clean=false and may not be cited; commit and re-run to quote it",
              file=sys.stderr)
    return {"command": command, "commit": commit or "unknown", "clean": clean}


def _timed_rate(step_block: Callable[[], int], min_time: float, repeats: int) -> float:
    """Median env-steps/s of ``repeats`` timings, each at least ``min_time`` seconds."""
    step_block()  # warm-up
    rates = []
    for _ in range(repeats):
        steps, start = 0, time.perf_counter()
        while True:
            steps += step_block()
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        rates.append(steps / elapsed)
    return statistics.median(rates)


def _hover_like_actions(env, rng: np.random.Generator) -> np.ndarray:
    """Near-hover commands with small random rates: long episodes, like a flying policy."""
    actions = np.zeros((env.num_envs, 4), dtype=np.float32)
    actions[:, 0] = env.drone.hover_action
    actions += rng.uniform(-0.05, 0.05, actions.shape).astype(np.float32)
    return actions


#: What `icarus bench` measures when no --backend is given: the engines ICARUS ships.
#: Plugins (a third-party simulator can take minutes per instance to build) and the mavlink
#: client (it needs a simulator to talk to) are measured on request, by --backend.
DEFAULT_BACKENDS = ("mujoco", "pybullet")
#: Seconds a per-env loop may spend building its separate instances; past it the loop is
#: timed on the instances built so far (recorded as ``instances``).
PER_ENV_BUILD_BUDGET_S = 60.0


def bench_stepping(backend: str, num_envs: int, mode: str, physics_hz: int, control_hz: int,
                   min_time: float = 0.3, repeats: int = 3, block: int = 20,
                   drone: DroneParams = RACER,
                   build_budget_s: float = PER_ENV_BUILD_BUDGET_S,
                   built: dict[str, int] | None = None) -> float:
    """env-steps/s of ``num_envs`` drones, in one batched env or in a loop over separate
    one-drone envs (``mode = "per_env"``; ``built["instances"]`` is set to how many were
    built when ``build_budget_s`` cut the building short)."""
    from . import make_env

    overrides = {"physics_hz": physics_hz, "control_hz": control_hz, "drone": drone}
    rng = np.random.default_rng(0)
    if mode == "batched":
        env = make_env(backend, "circle-8", num_envs=num_envs, seed=0, **overrides)
        env.reset(seed=0)
        actions = _hover_like_actions(env, rng)

        def step_block() -> int:
            for _ in range(block):
                env.step(actions)
            return block * num_envs

        try:
            return _timed_rate(step_block, min_time, repeats)
        finally:
            env.close()
    envs, start = [], time.perf_counter()
    for i in range(num_envs):
        envs.append(make_env(backend, "circle-8", num_envs=1, seed=i, **overrides))
        if time.perf_counter() - start > build_budget_s and len(envs) < num_envs:
            if built is not None:
                built["instances"] = len(envs)
            break
    for env in envs:
        env.reset()
    actions = _hover_like_actions(envs[0], rng)
    per_block = max(1, block // max(1, num_envs // 16))

    def step_block() -> int:
        for _ in range(per_block):
            for env in envs:
                env.step(actions)
        return per_block * num_envs

    try:
        return _timed_rate(step_block, min_time, repeats)
    finally:
        for env in envs:
            env.close()


def ideal_version(drone: DroneParams) -> DroneParams:
    """The same airframe with every effect of the drone model off (the ideal model)."""
    return drone.model_copy(update={
        "name": f"{drone.name}-ideal", "motor_time_constant": 0.0,
        "motor_time_constant_down": None, "idle_thrust_fraction": 0.0, "airmode": False,
        "command_latency": 0.0, "thrust_latency": None, "rate_controller": "first_order",
        "rate_integral_gain": (0.0, 0.0, 0.0), "rate_derivative_gain": (0.0, 0.0, 0.0),
        "drag_linear": (0.0, 0.0, 0.0), "drag_quadratic": (0.0, 0.0, 0.0),
    })


def bench_drone_cost(backend: str = "mujoco", num_envs: int = 256, drone: DroneParams = AIGP,
                     min_time: float = 0.3, repeats: int = 3) -> dict[str, Any]:
    """Env-step time of the full drone model against the ideal one, same airframe, side by
    side: the two are timed in alternation, repeat by repeat, so load changes hit both."""
    ideal = ideal_version(drone)
    rates: dict[str, list[float]] = {"ideal": [], "full": []}
    for _ in range(repeats):
        for key, params in (("ideal", ideal), ("full", drone)):
            rates[key].append(bench_stepping(backend, num_envs, "batched", 500, 50,
                                             min_time=min_time, repeats=1, drone=params))
    ideal_rate, full_rate = statistics.median(rates["ideal"]), statistics.median(rates["full"])
    return {
        "backend": backend, "num_envs": num_envs, "physics_hz": 500, "control_hz": 50,
        "drone": drone.name, "effects": drone.effects(),
        "ideal_env_steps_per_s": ideal_rate, "full_env_steps_per_s": full_rate,
        "cost_ratio": ideal_rate / full_rate,  # full step time / ideal step time
    }


def bench_sb3(backend: str = "mujoco", repeats: int = 3, rollouts: int = 2) -> dict[str, Any]:
    """PPO env-steps/s with today's training defaults (``env_steps_per_s``), with the
    previous defaults -- 1 torch thread, float32 -- (``baseline_env_steps_per_s``), and with
    today's defaults on the null env, all in one process, alternated repeat by repeat so a
    change of load on the machine hits every one."""
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from . import make_env
    from .config import TrainConfig
    from .policies.sb3.ppo import build_ppo, resolve_precision
    from .policies.sb3.vecenv import RaceVecEnv

    today = TrainConfig()
    baseline = TrainConfig(torch_threads=1, precision="float32")
    steps = today.n_steps * today.num_envs * rollouts

    def threads(train: TrainConfig) -> int:
        return train.torch_threads or torch.get_num_threads()

    def venv():
        return RaceVecEnv(make_env(backend, "circle-8", num_envs=today.num_envs, seed=0,
                                   random_start_gate=True))

    def build(env, train: TrainConfig):
        torch.set_num_threads(threads(train))
        env = VecNormalize(env, norm_obs=train.normalize_obs, norm_reward=False)
        model = build_ppo(env, train)
        model.learn(train.n_steps * train.num_envs)  # warm-up
        return model, train

    models = {"env": build(venv(), today), "baseline": build(venv(), baseline),
              "null": build(NullVecEnv(today.num_envs), today)}
    rates: dict[str, list[float]] = {key: [] for key in models}
    env_share: list[float] = []
    for _ in range(repeats):
        for key, (model, train) in models.items():
            torch.set_num_threads(threads(train))
            start = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            rates[key].append(steps / (time.perf_counter() - start))
    for model, _ in models.values():
        model.get_env().close()
    rate = {key: statistics.median(values) for key, values in rates.items()}
    # the share of wall time the env's own stepping takes: 1 - (time on the null env /
    # time on the real env), at today's defaults
    env_share = 1.0 - rate["env"] / rate["null"]
    return {
        "backend": backend,
        "num_envs": today.num_envs,
        "n_steps": today.n_steps,
        "batch_size": today.batch_size,
        "n_epochs": today.n_epochs,
        "torch_threads": threads(today),
        "precision": resolve_precision(today.precision),
        "env_steps_per_s": rate["env"],
        "baseline": {"torch_threads": 1, "precision": "float32"},
        "baseline_env_steps_per_s": rate["baseline"],
        "speedup": rate["env"] / rate["baseline"],
        "null_env_steps_per_s": rate["null"],
        "ratio": rate["env"] / rate["null"],
        "env_time_share": env_share,
    }


def run_bench(backends: list[str], num_envs: tuple[int, ...] = NUM_ENVS,
              rates: tuple[tuple[int, int], ...] = RATES, sb3: bool = True,
              min_time: float = 0.3, repeats: int = 3, drone: DroneParams = RACER,
              drone_cost: bool = True, learner: bool = True,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """All stepping figures for ``backends``, then the SB3 figure; the JSON of `icarus bench`."""
    results = []
    for backend in backends:
        for physics_hz, control_hz in rates:
            for n in num_envs:
                for mode in ("batched", "per_env"):
                    built: dict[str, int] = {}
                    value = bench_stepping(backend, n, mode, physics_hz, control_hz,
                                           min_time=min_time, repeats=repeats, drone=drone,
                                           built=built)
                    row = {"backend": backend, "num_envs": n, "mode": mode,
                           "physics_hz": physics_hz, "control_hz": control_hz,
                           "env_steps_per_s": value, **built}
                    results.append(row)
                    if progress:
                        cut = (f" (timed on {built['instances']} instances: building more "
                               f"passed {PER_ENV_BUILD_BUDGET_S:.0f} s)" if built else "")
                        progress(f"{backend:<9} {mode:<8} n={n:<4} {physics_hz}/{control_hz} Hz: "
                                 f"{value:>9,.0f} env-steps/s{cut}")
    report: dict[str, Any] = {"machine": _machine(), "drone": drone.name, "results": results}
    if drone_cost:
        cost_backend = "mujoco" if "mujoco" in backends else backends[0]
        full = drone if drone.effects() else AIGP
        report["drone_cost"] = cost = bench_drone_cost(cost_backend, drone=full,
                                                       min_time=min_time, repeats=repeats)
        if progress:
            progress(f"drone model {cost['drone']} on {cost_backend}, 256 envs: ideal "
                     f"{cost['ideal_env_steps_per_s']:,.0f}, full "
                     f"{cost['full_env_steps_per_s']:,.0f} env-steps/s "
                     f"({cost['cost_ratio']:.2f}x the step time)")
    if sb3:
        report["sb3"] = bench_sb3(repeats=repeats)
        if progress:
            s = report["sb3"]
            progress(f"sb3 ppo   {s['backend']} {s['env_steps_per_s']:,.0f} env-steps/s "
                     f"(previous defaults {s['baseline_env_steps_per_s']:,.0f}), null env "
                     f"{s['null_env_steps_per_s']:,.0f} ({100 * s['ratio']:.0f} %)")
    if learner:
        from .learner_bench import bench_learner

        report["learner"] = lrn = bench_learner(repeats=repeats)
        if progress:
            progress(f"learner   {lrn['learner']} {lrn['net_arch']} {lrn['backend']} "
                     f"{lrn['env_steps_per_s']:,.0f} env-steps/s (sb3 at 7e78d94's defaults "
                     f"{lrn['baseline_env_steps_per_s']:,.0f}: {lrn['speedup']:.2f}x), null "
                     f"env {lrn['null_env_steps_per_s']:,.0f}, env "
                     f"{100 * lrn['env_time_share']:.0f} % of an iteration")
    report["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return report


def find(report: dict[str, Any], backend: str, num_envs: int, mode: str,
         physics_hz: int, control_hz: int) -> float | None:
    for row in report["results"]:
        if (row["backend"], row["num_envs"], row["mode"], row["physics_hz"],
                row["control_hz"]) == (backend, num_envs, mode, physics_hz, control_hz):
            return row["env_steps_per_s"]
    return None


def targets(report: dict[str, Any]) -> list[tuple[str, float | None, float, bool]]:
    """(what, measured ratio, target ratio, met) for the targets: ratios of figures measured
    in this one run only (figures of other projects live in docs/results.md, not here)."""
    out = []
    mj = find(report, "mujoco", 256, "batched", 240, 30)
    mj_loop = find(report, "mujoco", 256, "per_env", 240, 30)
    pb = find(report, "pybullet", 64, "batched", 240, 30)
    pb_loop = find(report, "pybullet", 64, "per_env", 240, 30)
    if mj is not None and mj_loop:
        r = mj / mj_loop
        out.append(("mujoco 256 envs batched vs per-env loop", r, 10.0, r >= 10.0))
    if pb is not None and pb_loop:
        r = pb / pb_loop
        out.append(("pybullet 64 envs batched vs per-env loop", r, 5.0, r >= 5.0))
    if "drone_cost" in report:
        r = report["drone_cost"]["cost_ratio"]
        out.append(("full drone model step time vs ideal, 256 envs", r, 1.3, r <= 1.3))
    if "sb3" in report:
        r = report["sb3"]["ratio"]
        out.append(("sb3 ppo on mujoco env vs null env", r, 0.8, r >= 0.8))
        if "speedup" in report["sb3"]:
            r = report["sb3"]["speedup"]
            out.append(("sb3 ppo, today's defaults vs the previous (1 thread, float32)", r,
                        2.0, r >= 2.0))
    if "learner" in report:
        r = report["learner"]["speedup"]
        out.append(("default learner vs sb3 ppo at 7e78d94's defaults", r, 3.0, r >= 3.0))
        share = report["learner"]["env_time_share"]
        out.append(("env share of a default-learner iteration (a fraction, at most)", share, 0.2,
                    share <= 0.2))
    return out


def plot_scaling(report: dict[str, Any], path) -> None:
    """Time per env-step against num_envs, per backend and mode, both rate settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = sorted({(r["physics_hz"], r["control_hz"]) for r in report["results"]}, reverse=True)
    fig, axes = plt.subplots(1, len(rates), figsize=(5.5 * len(rates), 4.2), squeeze=False)
    for ax, (physics_hz, control_hz) in zip(axes[0], rates, strict=True):
        for backend in sorted({r["backend"] for r in report["results"]}):
            for mode, style in (("batched", "-o"), ("per_env", "--s")):
                rows = sorted(
                    (r for r in report["results"]
                     if (r["backend"], r["mode"], r["physics_hz"], r["control_hz"])
                     == (backend, mode, physics_hz, control_hz)),
                    key=lambda r: r["num_envs"],
                )
                if rows:
                    ax.plot([r["num_envs"] for r in rows],
                            [1e6 / r["env_steps_per_s"] for r in rows], style,
                            label=f"{backend} {mode.replace('_', '-')}")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("num_envs (drones)")
        ax.set_ylabel("time per env-step (us)")
        ax.set_title(f"{physics_hz} Hz physics / {control_hz} Hz control")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"ICARUS stepping cost, {report['machine']['cpu']}, "
                 f"{report['machine']['cores']} cores", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def markdown(report: dict[str, Any]) -> str:
    """The stepping figures as a Markdown table (for docs/results.md)."""
    backends = sorted({r["backend"] for r in report["results"]})
    counts = sorted({r["num_envs"] for r in report["results"]})
    rates = sorted({(r["physics_hz"], r["control_hz"]) for r in report["results"]}, reverse=True)
    lines = ["| backend | rates (Hz) | mode | " + " | ".join(f"n={n}" for n in counts) + " |",
             "| --- | --- | --- | " + " | ".join("---:" for _ in counts) + " |"]
    for backend in backends:
        for physics_hz, control_hz in rates:
            for mode in ("batched", "per_env"):
                cells = [find(report, backend, n, mode, physics_hz, control_hz) for n in counts]
                lines.append(f"| {backend} | {physics_hz}/{control_hz} | {mode} | "
                             + " | ".join("-" if c is None else f"{c:,.0f}" for c in cells)
                             + " |")
    return "\n".join(lines)
