"""Physical parameters of a quadrotor, and the presets.

One ``DroneParams`` drives every engine: each backend generates its model
(MJCF, PyBullet bodies) from these numbers in code, so MuJoCo and PyBullet
fly the same drone.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field, field_validator

from .errors import IcarusUserError
from .state import GRAVITY


class DroneParams(BaseModel):
    """A quadrotor in X configuration, rigid body, thrust along body +z."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(description="Preset name, for reports.")
    mass: float = Field(gt=0, description="Total mass, kg.")
    inertia: tuple[float, float, float] = Field(description="Principal inertia, kg m^2.")
    arm_length: float = Field(gt=0, description="Centre to motor, m.")
    thrust_to_weight: float = Field(gt=1, description="Total max thrust / weight.")
    yaw_torque_coeff: float = Field(
        gt=0, description="Reaction torque per unit motor thrust, N m / N (= m)."
    )
    max_body_rate: tuple[float, float, float] = Field(
        description="Body-rate command range for roll, pitch, yaw, rad/s."
    )
    rate_gain: tuple[float, float, float] = Field(
        description="Rate-loop bandwidth Kp (1/s): the closed loop tracks w_des with time "
        "constant 1/Kp while the motors are not saturated."
    )
    motor_time_constant: float = Field(
        default=0.0, ge=0, description="First-order motor lag, s; 0 disables it."
    )
    collision_radius: float = Field(gt=0, description="Bounding radius for ground contact, m.")

    @field_validator("inertia", "max_body_rate", "rate_gain")
    @classmethod
    def _positive(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(v) and v > 0 for v in value):
            raise ValueError(f"all three entries must be finite and > 0, got {value}")
        return value

    @property
    def max_total_thrust(self) -> float:
        """N."""
        return self.thrust_to_weight * self.mass * GRAVITY

    @property
    def max_motor_thrust(self) -> float:
        """N, per motor."""
        return self.max_total_thrust / 4.0

    @property
    def max_collective_accel(self) -> float:
        """Mass-normalized collective thrust at full throttle, m/s^2."""
        return self.thrust_to_weight * GRAVITY

    @property
    def hover_action(self) -> float:
        """The thrust action in [-1, 1] that balances gravity."""
        return 2.0 / self.thrust_to_weight - 1.0


# 5-inch-class racer. Mass, inertia, arm length and thrust/weight are the
# quadrotor of Foehn, Romero, Scaramuzza, "Time-optimal planning for quadrotor
# waypoint flight", Science Robotics 6(56), 2021. The yaw torque
# coefficient is an assumption typical of 5-inch propellers (rotor drag torque
# about 1-2 % of thrust times 1 m). Body-rate limits follow Betaflight-style
# acro rates (about 570 deg/s roll/pitch, 290 deg/s yaw); the rate gain gives a
# 30 ms rate-loop time constant.
RACER = DroneParams(
    name="racer",
    mass=0.85,
    inertia=(1.0e-3, 1.0e-3, 1.7e-3),
    arm_length=0.15,
    thrust_to_weight=3.3,
    yaw_torque_coeff=0.016,
    max_body_rate=(10.0, 10.0, 5.0),
    rate_gain=(33.0, 33.0, 20.0),
    motor_time_constant=0.0,
    collision_radius=0.15,
)

# Crazyflie 2.x. Mass, inertia and arm length from J. Foerster, "System
# identification of the Crazyflie 2.0 nano quadrocopter", ETH Zurich 2015, as
# carried by gym-pybullet-drones' cf2x.urdf; thrust/weight 2.25 from the same
# URDF's thrust2weight; yaw torque coefficient km/kf = 7.94e-12 / 3.16e-10.
CRAZYFLIE = DroneParams(
    name="crazyflie",
    mass=0.027,
    inertia=(1.4e-5, 1.4e-5, 2.17e-5),
    arm_length=0.0397,
    thrust_to_weight=2.25,
    yaw_torque_coeff=7.94e-12 / 3.16e-10,
    max_body_rate=(8.0, 8.0, 4.0),
    rate_gain=(25.0, 25.0, 15.0),
    motor_time_constant=0.0,
    collision_radius=0.06,
)

PRESETS: dict[str, DroneParams] = {p.name: p for p in (RACER, CRAZYFLIE)}


def get_preset(name: str) -> DroneParams:
    """The preset called ``name``; a clear error naming the choices otherwise."""
    from .registry import did_you_mean

    if name not in PRESETS:
        raise IcarusUserError(f"unknown drone preset {name!r}{did_you_mean(name, PRESETS)}")
    return PRESETS[name]
