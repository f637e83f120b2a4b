"""``EnvConfig``: every setting of a racing env (timing, drone, observation, reward,
sensors, camera, randomization, start poses), validated and closed (a misspelled key is
an error that names it). The ``[env]`` table of a run config is one of these."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .camera import CameraConfig
from .drone import PRESETS, DroneParams, resolve_drone
from .dynamics.randomize import RandomizeConfig
from .errors import IcarusUserError, format_validation_error
from .estimation.config import EstimatorConfig
from .reward import RewardConfig


class EnvConfig(BaseModel):
    """Everything about an env that is not the track or the backend."""

    model_config = ConfigDict(extra="forbid")

    drone: str | DroneParams = Field(
        "racer",
        description="Drone: a preset name (`icarus drones`), a drone TOML file (read when the "
        "config is built, so a saved config carries the drone itself) or its fields as a table.",
    )
    physics_hz: int = Field(500, ge=50, le=20_000, description="Physics rate, Hz.")
    control_hz: int = Field(50, ge=1, le=1000, description="Policy rate, Hz.")
    episode_time: float = Field(
        20.0, gt=0, le=3600, allow_inf_nan=False, description="Time limit (truncation), s."
    )
    random_start_gate: bool = Field(
        False,
        description="Start each episode just past a random gate k, targeting gate k+1 "
        "(or at the track's start pose, drawn like one more gate).",
    )
    start_trajectory: str | None = Field(
        None,
        description="A lap of this track to start on (`icarus optimal --track T --drone D "
        "--out FILE.npz`): a share of episodes (start_trajectory_share) starts at a random "
        "time along it, with its position, velocity, attitude and body rates and the gates it "
        "has passed by then. A training aid: the pilot practises from the states of the fast "
        "line, not only from rest. A fixed track only.",
    )
    start_trajectory_share: float = Field(
        0.5, ge=0, le=1, allow_inf_nan=False,
        description="Share of episodes that start on start_trajectory (the rest as usual).",
    )
    start_position_noise: float = Field(
        0.1, ge=0, le=2, allow_inf_nan=False, description="Uniform +- noise on start x, y, z, m."
    )
    start_yaw_noise: float = Field(
        0.1, ge=0, le=3.2, allow_inf_nan=False, description="Uniform +- noise on start yaw, rad."
    )
    imu_accel_noise: float = Field(0.0, ge=0, allow_inf_nan=False, description="Std, m/s^2.")
    imu_gyro_noise: float = Field(0.0, ge=0, allow_inf_nan=False, description="Std, rad/s.")
    observation: Literal["race39", "gate_frame", "gate_pose", "deployable"] = Field(
        "race39",
        description="Observation layout: 'race39' (39-D) has world position, velocity and "
        "yaw; 'gate_frame' the same slots in a frame on the last passed gate (or the start "
        "pose): no absolute position or heading, altitude kept (the ground is an obstacle); "
        "'gate_pose' the gate frame with the next two gates' passage directions scaled to "
        "their openings in two slots that repeated the velocity; "
        "'deployable' (62-D) what a pilot without pose gets: IMU, last action, race status "
        "and the camera's gate corners ([env.camera]). See docs/observation.md.",
    )
    state_source: Literal["truth", "estimate"] = Field(
        "truth",
        description="What a state observation (race39, gate_frame, gate_pose) is built from: "
        "'truth' (the simulator's state) or 'estimate' (the visual-inertial filter's, from the "
        "IMU, the camera model's gate corners and the race status only: [env.estimator], "
        "docs/estimation.md), so a pilot trained on the truth flies on the estimate unchanged.",
    )
    estimator: EstimatorConfig = Field(
        default_factory=EstimatorConfig,
        description="The filter of state_source = 'estimate' (icarus.estimation).",
    )
    camera: CameraConfig = Field(
        default_factory=CameraConfig,
        description="The camera of the deployable observation (icarus.camera).",
    )
    hover_tolerance: float = Field(
        0.3, gt=0, allow_inf_nan=False,
        description="Hover task: success if within this distance of the target at the time limit.",
    )
    gate_depth: float = Field(
        0.26, ge=0, le=2, allow_inf_nan=False,
        description="Depth of every gate's frame along its passage direction, m: the drone "
        "(its drone's collision_radius) hits the frame anywhere in that depth, from the front "
        "or the side. 0.26: the competition's gates (official specification); 0: a flat gate.",
    )
    reward: RewardConfig = Field(default_factory=RewardConfig)
    backend_options: dict[str, Any] = Field(
        default_factory=dict,
        description="Options for the backend (its own settings: a simulator's address, a "
        "solver flag); validated by the backend's ``options_model``.",
    )
    randomize: RandomizeConfig = Field(
        default_factory=RandomizeConfig,
        description="Domain randomization: per-episode, per-drone draws (icarus.dynamics."
        "randomize); empty: none.",
    )

    @field_validator("drone", mode="before")
    @classmethod
    def _drone(cls, value: Any) -> Any:
        if isinstance(value, str) and value not in PRESETS:
            return resolve_drone(value)  # a file: loaded now, errors name it
        return value

    @property
    def drone_name(self) -> str:
        return self.drone if isinstance(self.drone, str) else self.drone.name

    @model_validator(mode="after")
    def _rates(self) -> EnvConfig:
        if self.episode_time * self.control_hz < 1:
            raise ValueError(
                f"episode_time ({self.episode_time} s) is shorter than one control period "
                f"(1/{self.control_hz} s); use at least {1 / self.control_hz:g} s"
            )
        if self.physics_hz % self.control_hz:
            raise ValueError(
                f"physics_hz ({self.physics_hz}) must be a whole multiple of control_hz "
                f"({self.control_hz}); for example {self.control_hz * 10}"
            )
        return self

    @model_validator(mode="after")
    def _estimate_needs_a_state_view(self) -> EnvConfig:
        if self.state_source == "estimate" and self.observation == "deployable":
            raise ValueError(
                "state_source = 'estimate' fills a state observation (race39, gate_frame, "
                "gate_pose) from the estimator; the 'deployable' observation reads the "
                "sensors themselves: drop state_source or pick a state observation")
        return self

    @classmethod
    def build(cls, config: EnvConfig | dict | None = None, **overrides: Any) -> EnvConfig:
        """Defaults < ``config`` < ``overrides``, with user-facing errors."""
        data = config.model_dump() if isinstance(config, EnvConfig) else dict(config or {})
        data.update(overrides)
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise IcarusUserError(format_validation_error(exc, "env config")) from None


