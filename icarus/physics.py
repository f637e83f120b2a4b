"""Physics as a component: the small protocol every backend implements, and its spec.

The env (``icarus.env.DroneRacingEnv``) owns the race; a physics object owns only the
drones' motion. It is built from a ``PhysicsSpec`` (what the env decided: how many
drones, which drone and its per-env batch of figures, the timing, the backend's own
validated options and its random stream) and does four things:

- ``reset(env_ids, state)``: put drones ``env_ids`` in ``state`` (rows in that order;
  every other drone untouched). With randomization on, ``spec.drone_batch`` already
  holds those envs' new figures: an engine applies them to its bodies here;
- ``step(command)``: advance every drone one control period under the (N, 4) CTBR
  command (mass-normalized collective thrust m/s^2 along body +z, body rates rad/s FLU);
- ``state()``: the current ``DroneState`` of all drones (float64, quaternion
  scalar-first; ``specific_force`` the IMU's mean over the period, or None to let the
  env estimate it from the velocity change);
- ``close()``: release what it holds.

Backends subclass ``Physics`` (or implement the same methods and class attributes) and
register the class under the entry-point group ``icarus.backends``. Nothing here reads
the env: what a backend may use is exactly the spec. A test can drive the race core
with a fake physics object (tests/test_physics_component.py).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .drone import DroneParams
from .dynamics import DroneBatch, DroneDynamics
from .state import DroneState


@dataclass
class PhysicsSpec:
    """What a physics object is built from (every field set by the env)."""

    num_envs: int
    drone: DroneParams  # the nominal drone
    drone_batch: DroneBatch  # per-env figures (randomized rows rewritten before reset)
    physics_hz: int
    control_hz: int
    options: Any = None  # the backend's validated ``[env] backend_options`` (its model)
    rng: np.random.Generator | None = None  # the backend's own random stream
    seed: int = 0  # an int drawn from ``rng``, for a simulator that takes a seed
    randomized: bool = False  # whether ``drone_batch`` changes per episode
    max_latency: float = 0.0  # s, the longest command latency a randomized drone may draw
    config: Any = None  # the env's whole EnvConfig (read-only: observation, camera, ...)
    track: Any = None  # the first track flown (a simulator that builds its course reads it)
    max_steps: int = 0  # control steps per episode

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz

    @property
    def substeps(self) -> int:
        """Physics steps per control period (physics_hz is a multiple of control_hz)."""
        return self.physics_hz // self.control_hz

    def drone_dynamics(self) -> DroneDynamics:
        """The shared drone model for an engine backend (latency, rate loop, mixer,
        motors, drag): one instance for every drone, reading ``drone_batch`` at the
        physics rate."""
        return DroneDynamics(self.drone, self.num_envs, self.physics_dt, self.drone_batch,
                             self.max_latency)


class Physics(ABC):
    """The base of physics backends: the class attributes the tools read, the spec, and
    the simulator clock of a backend with a fixed step of its own."""

    #: Registry name.
    backend_name: ClassVar[str] = "abstract"
    #: The pydantic model of the backend's ``[env] backend_options`` (None: it takes none).
    options_model: ClassVar[type | None] = None
    #: For a simulator with an airframe of its own: the drone (preset or file) that
    #: describes it; ``icarus check-backend`` and the contract tests use it by default.
    default_drone: ClassVar[str | None] = None
    #: Conformance checks the backend is known to fail, with the reason (shown, not hidden).
    known_deviations: ClassVar[dict[str, str]] = {}
    #: A simulator with a fixed step of its own declares its rate here (Hz); ``step`` then
    #: advances it ``native_steps()`` of its steps per control period.
    native_hz: ClassVar[float | None] = None
    #: The most drones one instance can fly (None: no limit).
    max_envs: ClassVar[int | None] = None

    def __init__(self, spec: PhysicsSpec):
        self.spec = spec
        self._native_period = 0  # control periods the simulator's own clock has run

    @abstractmethod
    def reset(self, env_ids: np.ndarray, state: DroneState) -> None:
        """Set drones ``env_ids`` to ``state``; other drones exactly as they are."""

    @abstractmethod
    def step(self, command: np.ndarray) -> None:
        """Advance every drone one control period under the (N, 4) CTBR command."""

    @abstractmethod
    def state(self) -> DroneState:
        """The current state of all drones."""

    def observer(self) -> Any:
        """An observer that replaces the env's own (``icarus.observers.Observer``), for a
        simulator whose sensors give the observation themselves (a camera stream); None:
        the env observes the state this component reports."""
        return None

    def close(self) -> None:  # noqa: B027  (optional: most engines hold nothing to free)
        """Release engine resources (optional)."""

    def native_steps(self) -> int:
        """How many of the simulator's own steps (``native_hz``) this control period takes:
        ``floor((k + 1) r) - floor(k r)`` for period ``k`` and ``r = native_hz /
        control_hz``, so the count alternates (240 Hz under 50 Hz control: 5, 5, 5, 5, 4)
        and after any number of periods the simulator is less than one of its own steps
        from the control clock. Call it once per ``step``; without ``native_hz`` it is
        the spec's substeps."""
        if self.native_hz is None:
            return self.spec.substeps
        k = self._native_period
        self._native_period += 1
        return native_step_count(k, self.native_hz, self.spec.control_hz)


def native_step_count(period: int, native_hz: float, control_hz: float) -> int:
    """The simulator's own steps in control period ``period``: ``floor((k + 1) r) -
    floor(k r)`` with ``r = native_hz / control_hz`` (see ``Physics.native_steps``)."""
    ratio = native_hz / control_hz
    return int(math.floor((period + 1) * ratio + 1e-9) - math.floor(period * ratio + 1e-9))


def is_physics_class(obj: Any) -> bool:
    """Whether ``obj`` is a physics backend class (has the component's methods)."""
    return isinstance(obj, type) and all(callable(getattr(obj, name, None))
                                         for name in ("reset", "step", "state"))
