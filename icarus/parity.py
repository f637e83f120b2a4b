"""Backend parity: fly one open-loop command sequence on two backends and compare.

``open_loop_commands`` builds a CTBR sequence that exercises every axis of
the rate loop and the thrust path: a take-off, a roll-rate step (out and
back), a pitch-rate step (out and back) and a yaw-rate step, then a level
climb. ``compare_backends`` converts it to actions with
``icarus.control.command_to_action``, flies it through the full env API
(``reset`` then ``step``) on two backends from the same start state (start
noise off), and returns the position, attitude, velocity and body-rate
differences at every control step.

Open loop is the strict test: nothing corrects a difference once it
appears, so the differences measure what the engines disagree on
(integrator, force application, frame conversions), not what a pilot hides.
MuJoCo and PyBullet both run the shared drone model (``icarus.dynamics``), so their
parity is a plumbing check: it shows both wire the model in and integrate it alike, not
that the model is a good drone. A simulator with its own airframe is held to the loose
bound of ``icarus.conformance.SIMULATOR_PARITY_M`` instead of these tolerances.
An attitude difference ``d_theta`` grows into a position difference of about
``g d_theta t^2 / 2``, which is why the tolerances are stated at 1 s and at
the end of the 2 s sequence separately; see docs/results.md, "Backend parity".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .control import command_to_action
from .errors import IcarusUserError
from .state import GRAVITY, DroneState
from .tracks import Gate, Track

#: Tolerances of the MuJoCo/PyBullet comparison (racer preset, 500 Hz physics,
#: 50 Hz control), as (time s, bound) pairs checked by ``ParityResult.within``.
#: Justified in docs/results.md, "Backend parity".
#: They hold for physics_hz >= 500: the engines differ by their integrators'
#: first-order bias, which shrinks in proportion to the physics time step.
POSITION_TOLERANCE: dict[float, float] = {1.0: 0.01, 2.0: 0.02}  # m
ATTITUDE_TOLERANCE: dict[float, float] = {1.0: 0.005, 2.0: 0.005}  # rad

#: The open-loop sequence, as (start s, end s, thrust in g, roll, pitch, yaw rate in rad/s).
#: Thrust is a multiple of g (mass-normalized) so the sequence fits any preset.
SEQUENCE: tuple[tuple[float, float, float, float, float, float], ...] = (
    (0.00, 0.40, 1.30, 0.0, 0.0, 0.0),  # take-off
    (0.40, 0.60, 1.10, 2.0, 0.0, 0.0),  # roll-rate step: +0.4 rad ...
    (0.60, 0.80, 1.10, -2.0, 0.0, 0.0),  # ... and back
    (0.80, 1.00, 1.10, 0.0, 2.0, 0.0),  # pitch-rate step: +0.4 rad ...
    (1.00, 1.20, 1.10, 0.0, -2.0, 0.0),  # ... and back
    (1.20, 1.70, 1.05, 0.0, 0.0, 2.0),  # yaw-rate step: +1 rad
    (1.70, 2.00, 1.05, 0.0, 0.0, 0.0),  # level coast
)

#: Start state: high above the ground in an arena large enough that nothing
#: in the 2 s sequence ends the episode (an end would reset the drone).
PARITY_TRACK = Track(
    name="parity",
    description="open-loop parity arena: one distant gate, wide bounds",
    gates=[Gate(position=(40.0, 0.0, 20.0))],
    start_position=(0.0, 0.0, 10.0),
    start_yaw=0.3,
    arena_min=(-50.0, -50.0, 0.0),
    arena_max=(50.0, 50.0, 50.0),
)


def open_loop_commands(control_hz: int, duration: float = 2.0) -> np.ndarray:
    """(T, 4) CTBR commands (mass-normalized thrust m/s^2, body rates rad/s) at ``control_hz``."""
    steps = int(round(duration * control_hz))
    t = (np.arange(steps) + 0.5) / control_hz  # the middle of each control period
    command = np.zeros((steps, 4))
    command[:, 0] = GRAVITY
    for start, end, thrust_g, roll, pitch, yaw in SEQUENCE:
        rows = (t >= start) & (t < end)
        command[rows] = [thrust_g * GRAVITY, roll, pitch, yaw]
    return command


def attitude_difference(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(N,) angle (rad) of the rotation between scalar-first unit quaternions ``qa``, ``qb``."""
    # q_rel = conj(qa) * qb; its angle is 2 atan2(|vector part|, |scalar part|),
    # accurate near 0 (2 acos(qa . qb) loses half the digits there).
    wa, va = qa[:, 0], qa[:, 1:]
    wb, vb = qb[:, 0], qb[:, 1:]
    w = wa * wb + np.einsum("nk,nk->n", va, vb)
    v = wa[:, None] * vb - wb[:, None] * va - np.cross(va, vb)
    return 2.0 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))


@dataclass
class ParityResult:
    """Trajectories on two backends and their differences, one row per control step.

    Row 0 is the start state (t = 0); row k the state after k control periods.
    """

    backends: tuple[str, str]
    time: np.ndarray  # (T+1,) s
    commands: np.ndarray  # (T, 4) CTBR
    states: tuple[DroneState, DroneState]  # each with T+1 rows
    position_error: np.ndarray = field(init=False)  # (T+1,) m, Euclidean
    attitude_error: np.ndarray = field(init=False)  # (T+1,) rad, rotation angle
    velocity_error: np.ndarray = field(init=False)  # (T+1,) m/s
    rate_error: np.ndarray = field(init=False)  # (T+1,) rad/s, body frame

    def __post_init__(self) -> None:
        a, b = self.states
        self.position_error = np.linalg.norm(a.position - b.position, axis=1)
        self.attitude_error = attitude_difference(a.quaternion, b.quaternion)
        self.velocity_error = np.linalg.norm(a.velocity - b.velocity, axis=1)
        self.rate_error = np.linalg.norm(a.angular_velocity - b.angular_velocity, axis=1)

    def at(self, t: float) -> dict[str, float]:
        """The worst differences up to time ``t`` (s)."""
        rows = self.time <= t + 1e-9
        return {
            "position_m": float(self.position_error[rows].max()),
            "attitude_rad": float(self.attitude_error[rows].max()),
            "velocity_mps": float(self.velocity_error[rows].max()),
            "rate_radps": float(self.rate_error[rows].max()),
        }

    def within(
        self,
        position: dict[float, float] | None = None,
        attitude: dict[float, float] | None = None,
    ) -> tuple[bool, list[str]]:
        """Whether the differences stay inside the tolerances, and the violations."""
        position = POSITION_TOLERANCE if position is None else position
        attitude = ATTITUDE_TOLERANCE if attitude is None else attitude
        problems = []
        for t, bound in position.items():
            got = self.at(t)["position_m"]
            if not got <= bound:
                problems.append(f"position {100 * got:.2f} cm > {100 * bound:.1f} cm by {t} s")
        for t, bound in attitude.items():
            got = self.at(t)["attitude_rad"]
            if not got <= bound:
                problems.append(f"attitude {1000 * got:.2f} mrad > {1000 * bound:.1f} mrad "
                                f"by {t} s")
        return not problems, problems

    def summary(self, times: tuple[float, ...] = (0.5, 1.0, 2.0)) -> dict[str, dict[str, float]]:
        return {f"{t:g}s": self.at(t) for t in times if t <= self.time[-1] + 1e-9}


def fly_open_loop(
    backend: str, commands: np.ndarray, **env_overrides
) -> DroneState:
    """Fly (T, 4) CTBR ``commands`` on ``backend`` from the parity start; T+1 states."""
    from . import make_env

    overrides = {"start_position_noise": 0.0, "start_yaw_noise": 0.0,
                 "random_start_gate": False, "episode_time": 3600.0}
    overrides.update(env_overrides)
    env = make_env(backend, PARITY_TRACK, num_envs=1, seed=0, **overrides)
    try:
        env.reset(seed=0)
        states = [env.physics_state()]
        actions = command_to_action(commands, env.drone)
        for k in range(commands.shape[0]):
            _, _, terminated, truncated, info = env.step(actions[k : k + 1])
            if terminated[0] or truncated[0]:
                raise IcarusUserError(
                    f"parity flight on {backend!r} ended at step {k} "
                    f"({info['crash_cause'][0]}); the comparison needs an uninterrupted flight"
                )
            states.append(env.physics_state())
    finally:
        env.close()
    return DroneState(*(
        np.concatenate([getattr(s, f) for s in states])
        for f in ("position", "quaternion", "velocity", "angular_velocity")
    ))


def compare_backends(
    backend_a: str = "mujoco",
    backend_b: str = "pybullet",
    duration: float = 2.0,
    commands: np.ndarray | None = None,
    **env_overrides,
) -> ParityResult:
    """Fly the same open-loop sequence on two backends; their differences over time.

    ``env_overrides`` are ``EnvConfig`` fields (``drone``, ``physics_hz``,
    ``control_hz``, ...), the same for both backends.
    """
    from .env import EnvConfig

    config = EnvConfig.build(None, **env_overrides)
    if commands is None:
        commands = open_loop_commands(config.control_hz, duration)
    commands = np.asarray(commands, dtype=np.float64)
    if commands.ndim != 2 or commands.shape[1] != 4:
        raise IcarusUserError(f"commands have shape {commands.shape}, expected (T, 4)")
    a = fly_open_loop(backend_a, commands, **env_overrides)
    b = fly_open_loop(backend_b, commands, **env_overrides)
    time = np.arange(commands.shape[0] + 1) / config.control_hz
    return ParityResult((backend_a, backend_b), time, commands, (a, b))
