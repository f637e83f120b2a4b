"""RewardShaper: named reward components, weights from config, optional normalization.

Every component is an (N,) array per step and is returned by name so that
training can log each one as ``reward/<name>``. The total is their sum
(times the normalization scale when enabled, which scales every component
alike so they always add up to the total).

Components (sign included in the component, weights are >= 0):

- ``progress``: potential-based, ``w * (phi(p_t) - phi(p_{t-1}))`` toward the
  target gate, so hovering still earns exactly nothing. ``phi`` is minus the
  distance to the gate centre (``progress_mode = "distance"``, the only mode:
  the former ``"axis"`` projection paid as much for passing 4 m beside a gate
  as for passing through it, and was removed).
- ``gate_pass``: ``w`` at each gate passage (sparse).
- ``velocity_alignment``: ``w * (v . n) * dt``, velocity along the target gate's
  normal (dense; per second of flight, so independent of the control rate).
- ``gate_speed``: ``w * |v|`` at each passage (sparse): speed through the gate.
- ``crash``: ``-w`` on a crash.
- ``time``: ``-w * dt``, a cost per second.
- ``orientation``: ``-w * (|roll| + |pitch|) * dt``.
- ``body_rate``: ``-w * |omega| * dt``.
- ``completion``: ``w`` when the course is complete.
- ``alive``: ``w * dt`` while flying (used by the hover task).
- ``perception``: ``-w * (1 - exp(-(delta / perception_angle)^4)) * dt``, where ``delta``
  is the angle between the camera's optical axis (``[env.camera] tilt_deg`` up from body
  forward) and the direction to the target gate's centre: a cost of losing the target from
  view, as a pilot that flies by its camera must not (after Song et al. 2021's
  perception-aware reward). A cost, not a bonus: a bonus per second in view pays for
  loitering before a gate (measured: a teacher with a bonus of 12 per second kept the gate
  in view and passed 1.5 gates per episode). Off by default (weight 0).
- ``overspeed``: ``-w * max(0, |v| - speed_limit) * dt`` while flying, a cost per (m/s above
  the limit) x s. Progress pays ``progress`` per metre, so above the limit a weight over
  ``progress`` makes each m/s more cost more than it earns: the pilot's cruise speed becomes
  a setting (a generalist that must finish unseen courses flies where it can still turn)
  instead of whatever the discount and the time cost buy. Off by default (weight 0).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

COMPONENTS = (
    "progress",
    "gate_pass",
    "velocity_alignment",
    "gate_speed",
    "crash",
    "time",
    "orientation",
    "body_rate",
    "completion",
    "alive",
    "perception",
    "overspeed",
)


class RewardConfig(BaseModel):
    """Weights of the reward components (all >= 0; the component carries the sign)."""

    model_config = ConfigDict(extra="forbid")

    progress: float = Field(1.0, ge=0, allow_inf_nan=False, description="Per metre of progress.")
    gate_pass: float = Field(10.0, ge=0, allow_inf_nan=False, description="Per gate passed.")
    velocity_alignment: float = Field(
        0.05, ge=0, allow_inf_nan=False, description="Per (m/s along the gate normal) x s."
    )
    gate_speed: float = Field(0.5, ge=0, allow_inf_nan=False, description="Per m/s at passage.")
    crash: float = Field(10.0, ge=0, allow_inf_nan=False, description="Per crash.")
    time: float = Field(0.5, ge=0, allow_inf_nan=False, description="Per second.")
    orientation: float = Field(0.02, ge=0, allow_inf_nan=False, description="Per rad x s of tilt.")
    body_rate: float = Field(0.01, ge=0, allow_inf_nan=False, description="Per rad/s x s.")
    completion: float = Field(20.0, ge=0, allow_inf_nan=False, description="On completion.")
    alive: float = Field(0.0, ge=0, allow_inf_nan=False, description="Per second flying.")
    perception: float = Field(
        0.0, ge=0, allow_inf_nan=False,
        description="Per second with the target gate off the camera's axis (0: off).")
    perception_angle_deg: float = Field(
        30.0, gt=0, le=180, allow_inf_nan=False,
        description="The perception reward's angular scale, deg (e^-1 of it at this angle).")
    overspeed: float = Field(
        0.0, ge=0, allow_inf_nan=False,
        description="Per (m/s above speed_limit) x s while flying (0: off).")
    speed_limit: float = Field(
        10.0, gt=0, allow_inf_nan=False,
        description="The overspeed cost's limit, m/s (speed, not a velocity component).")
    progress_mode: Literal["distance"] = Field(
        "distance",
        description="'distance': phi = -|p - gate|, the progress potential (the only mode).",
    )
    normalize: bool = Field(
        False, description="Divide by the running std of the discounted return (Welford)."
    )
    gamma: float = Field(0.99, gt=0, le=1, description="Discount of the normalized return.")

    @field_validator("progress_mode", mode="before")
    @classmethod
    def _no_axis(cls, value: object) -> object:
        if value == "axis":
            raise ValueError(
                "progress_mode 'axis' was removed: its potential (p - gate) . n paid as much "
                "for passing beside a gate as through it; use 'distance' (the default)"
            )
        return value


def progress_potential(
    position: np.ndarray, center: np.ndarray, normal: np.ndarray, mode: str
) -> np.ndarray:
    """(N,) potential of each drone with respect to its target gate (N, 3 arrays).

    ``normal`` and ``mode`` are part of the signature for potentials that use the gate's
    passage direction; the one mode, ``"distance"``, does not."""
    return -np.linalg.norm(position - center, axis=1)


class RunningStd:
    """Running mean/variance of a scalar stream: Welford, merged a batch at a time (Chan)."""

    def __init__(self) -> None:
        self.count = 0
        self.mean = 0.0
        self.m2 = 0.0

    def update(self, values: np.ndarray) -> None:
        values = np.asarray(values, dtype=np.float64).ravel()
        n = values.size
        if n == 0:
            return
        batch_mean = float(values.mean())
        batch_m2 = float(((values - batch_mean) ** 2).sum())
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        self.m2 += batch_m2 + delta * delta * self.count * n / total
        self.count = total

    @property
    def std(self) -> float:
        return float(np.sqrt(self.m2 / self.count)) if self.count > 1 else 1.0


class RewardShaper:
    """Computes the reward components for ``num_envs`` drones per step."""

    def __init__(self, config: RewardConfig, num_envs: int):
        self.config = config
        self.num_envs = num_envs
        self._return = np.zeros(num_envs)
        self.return_stats = RunningStd()

    def reset(self, env_ids: np.ndarray) -> None:
        """Envs ``env_ids`` start new episodes: forget their running returns."""
        self._return[env_ids] = 0.0

    def compute(
        self,
        *,
        potential_before: np.ndarray,
        potential_after: np.ndarray,
        passed: np.ndarray,
        crashed: np.ndarray,
        completed: np.ndarray,
        velocity: np.ndarray,
        gate_normal: np.ndarray,
        rpy: np.ndarray,
        angular_velocity: np.ndarray,
        dt: float,
        done: np.ndarray,
        view_angle: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Return ``(total, components)``; all arrays are (N,) float64. ``view_angle``
        (rad, (N,)): the target gate's angle off the camera axis (needed when the
        perception weight is above 0)."""
        w = self.config
        flying = ~crashed
        speed_at_pass = np.zeros(self.num_envs)  # sparse: norms only where a gate was passed
        speed_at_pass[passed] = np.linalg.norm(velocity[passed], axis=1)
        components = {
            "progress": w.progress * (potential_after - potential_before),
            "gate_pass": w.gate_pass * passed,
            "velocity_alignment": w.velocity_alignment
            * np.einsum("nk,nk->n", velocity, gate_normal)
            * dt,
            "gate_speed": w.gate_speed * speed_at_pass,
            "crash": -w.crash * crashed,
            "time": np.full(self.num_envs, -w.time * dt),
            "orientation": -w.orientation * (np.abs(rpy[:, 0]) + np.abs(rpy[:, 1])) * dt,
            "body_rate": -w.body_rate * np.linalg.norm(angular_velocity, axis=1) * dt,
            "completion": w.completion * completed,
            "alive": w.alive * dt * flying,
            "perception": (np.zeros(self.num_envs) if w.perception == 0 or view_angle is None
                           else -w.perception * dt * flying * (1.0 - np.exp(
                               -(view_angle / np.radians(w.perception_angle_deg)) ** 4))),
            "overspeed": (np.zeros(self.num_envs) if w.overspeed == 0
                          else -w.overspeed * dt * flying * np.maximum(
                              np.linalg.norm(velocity, axis=1) - w.speed_limit, 0.0)),
        }
        total = np.sum(list(components.values()), axis=0)
        if w.normalize:
            self._return = self._return * w.gamma + total
            self.return_stats.update(self._return)
            self._return[done] = 0.0
            scale = 1.0 / max(self.return_stats.std, 1e-8)
            components = {k: v * scale for k, v in components.items()}
            total = total * scale
        return total, components
