"""A hand-written pilot that flies through the gates from the observation alone.

It proves the physics, the rate controller and the gate logic end to end,
and it is the baseline a learned pilot has to beat. It reads nothing but
the 39-D observation (plus the drone's action mapping, which is part of the
env's public spaces, not of its state):

1. rebuild the world positions of the next two gates from the body-frame
   lookahead and the attitude;
2. estimate the target gate's passage direction ``d`` as the bisector of
   "drone -> gate" and "gate -> next gate" (the tangent of the racing line;
   for the last gate, simply "drone -> gate");
3. guidance: a velocity setpoint of ``cruise_speed`` along ``d`` plus a pull
   onto the line through the gate centre along ``d``;
4. a velocity loop gives the desired acceleration, which fixes the collective
   thrust and the desired body z axis; the heading follows ``d``;
5. an attitude loop on the rotation error gives the body-rate command.

The hover task (a single target, no lookahead beyond it) becomes a position
hold on the target.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from icarus.control import command_to_action
from icarus.drone import DroneParams
from icarus.observation import OBS_LAYOUT
from icarus.state import GRAVITY, euler_to_quat, quat_to_rotmat


class ScriptedPilotConfig(BaseModel):
    """Gains of the scripted pilot (SI units)."""

    model_config = ConfigDict(extra="forbid")

    cruise_speed: float = Field(5.0, gt=0, description="Speed along the racing line, m/s.")
    line_gain: float = Field(2.5, gt=0, description="Pull onto the line through the gate, 1/s.")
    velocity_gain: float = Field(3.0, gt=0, description="Velocity loop, 1/s.")
    slowdown: float = Field(
        1.5, ge=0, description="Speed cut per unit of (line offset / distance to the gate)."
    )
    bend_distance: float = Field(
        5.0, gt=0, description="Within this distance of a gate the line bends fully towards "
        "the next gate (the bisector), beyond twice it not at all, m.")
    floor: float = Field(1.0, ge=0, description="Altitude the pilot climbs back to, m.")
    min_speed_fraction: float = Field(0.3, gt=0, le=1, description="Floor of the speed cut.")
    attitude_gain: float = Field(9.0, gt=0, description="Attitude loop, 1/s.")
    max_tilt: float = Field(0.8, gt=0, lt=1.5, description="Tilt limit, rad.")
    hover_position_gain: float = Field(1.2, gt=0, description="Hover: position loop, 1/s.")
    max_speed: float = Field(8.0, gt=0, description="Velocity setpoint limit, m/s.")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


class ScriptedPilot:
    """Observation -> action, batched and stateless."""

    name = "scripted"

    def __init__(self, drone: DroneParams, config: ScriptedPilotConfig | None = None,
                 hover: bool = False):
        self.drone = drone
        self.config = config or ScriptedPilotConfig()
        self.hover = hover

    def reset(self, env_ids: np.ndarray | None = None) -> None:
        """Stateless: nothing to forget between episodes."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        c, L = self.config, OBS_LAYOUT
        obs = np.asarray(obs, dtype=np.float64)
        pos, vel, rpy = obs[:, L["position"]], obs[:, L["velocity"]], obs[:, L["rpy"]]
        rotmat = quat_to_rotmat(euler_to_quat(rpy))
        gate0 = pos + np.einsum("nij,nj->ni", rotmat, obs[:, L["gate0_rel_position"]])
        gate1 = pos + np.einsum("nij,nj->ni", rotmat, obs[:, L["gate1_rel_position"]])

        to_gate = gate0 - pos
        if self.hover:
            v_des = c.hover_position_gain * to_gate
            heading = np.zeros_like(pos)
            heading[:, 0] = 1.0
        else:
            onward = gate1 - gate0
            last = np.linalg.norm(onward, axis=1) < 1e-3
            # The onward leg bends the line only near the gate: far off, a line extended back
            # from the gate along a steep onward leg can run below the ground.
            dist = np.linalg.norm(to_gate, axis=1, keepdims=True)
            bend = np.where(last[:, None], 0.0, np.clip(2.0 - dist / c.bend_distance, 0.0, 1.0))
            direction = _unit(_unit(to_gate) + bend * _unit(onward))
            along = np.einsum("nk,nk->n", to_gate, direction)
            offset = to_gate - along[:, None] * direction  # from the drone to the line
            # Slow down while the line is still far off relative to the distance left.
            miss = np.linalg.norm(offset, axis=1) / np.maximum(along, 0.5)
            speed = c.cruise_speed * np.clip(1.0 - c.slowdown * miss, c.min_speed_fraction, 1.0)
            v_des = speed[:, None] * direction + c.line_gain * offset
            heading = direction
            low = pos[:, 2] < c.floor + 0.5  # never dive through the floor (the ground)
            v_des[low, 2] = np.maximum(v_des[low, 2], 2.0 * (c.floor + 0.5 - pos[low, 2]))
        speed = np.linalg.norm(v_des, axis=1, keepdims=True)
        v_des = v_des * np.minimum(1.0, c.max_speed / np.maximum(speed, 1e-9))

        acc = c.velocity_gain * (v_des - vel)
        horizontal = np.linalg.norm(acc[:, :2], axis=1, keepdims=True)
        limit = (GRAVITY + np.maximum(acc[:, 2:3], -0.8 * GRAVITY)) * np.tan(c.max_tilt)
        acc[:, :2] *= np.minimum(1.0, limit / np.maximum(horizontal, 1e-9))
        acc[:, 2] += GRAVITY
        acc[:, 2] = np.maximum(acc[:, 2], 0.2 * GRAVITY)

        z_des = _unit(acc)
        yaw = np.arctan2(heading[:, 1], heading[:, 0])
        x_heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
        y_des = _unit(np.cross(z_des, x_heading))
        x_des = np.cross(y_des, z_des)
        r_des = np.stack([x_des, y_des, z_des], axis=2)

        # e_R = 1/2 vee(R_des^T R - R^T R_des), body frame
        err = np.einsum("nji,njk->nik", r_des, rotmat)
        err = err - np.transpose(err, (0, 2, 1))
        e_rot = 0.5 * np.stack([err[:, 2, 1], err[:, 0, 2], err[:, 1, 0]], axis=1)
        rates = -c.attitude_gain * e_rot

        thrust = np.einsum("nk,nk->n", acc, rotmat[:, :, 2])
        command = np.concatenate([thrust[:, None], rates], axis=1)
        return command_to_action(command, self.drone).astype(np.float32)
