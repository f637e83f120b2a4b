"""``EstimatorConfig``: every figure the visual-inertial filter assumes (``[env.estimator]``).

Noise figures are continuous densities: an IMU whose readings at ``f`` Hz carry a white
noise of standard deviation ``s`` has a density of ``s / sqrt(f)``. The defaults are
sized for ICARUS's own sensors (a 50 Hz IMU that reads the mean specific force of each
control period, gate corners with 1 px noise) with room for the model errors of a
50 Hz strapdown integration at racing body rates; docs/estimation.md says how they were
chosen. ``None`` for a camera figure means "the env camera's own" ([env.camera]): the
estimator believes the camera is what the env says it is unless told otherwise (a
calibration error is modelled by setting these apart from the camera's).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class EstimatorConfig(BaseModel):
    """The error-state Kalman filter's noise model, priors, camera belief and robust kernel."""

    model_config = ConfigDict(extra="forbid")

    accel_noise_density: float = Field(
        0.25, gt=0, le=100, allow_inf_nan=False,
        description="Accelerometer white noise, m/s^2/sqrt(Hz) (velocity random walk); "
        "also covers the strapdown integration's own error.")
    gyro_noise_density: float = Field(
        0.02, gt=0, le=10, allow_inf_nan=False,
        description="Gyro white noise, rad/s/sqrt(Hz) (angle random walk).")
    accel_bias_walk: float = Field(
        0.002, ge=0, le=10, allow_inf_nan=False,
        description="Accelerometer bias random walk, m/s^3/sqrt(Hz).")
    gyro_bias_walk: float = Field(
        0.0002, ge=0, le=10, allow_inf_nan=False,
        description="Gyro bias random walk, rad/s^2/sqrt(Hz).")
    init_position_sigma: float = Field(
        0.15, gt=0, le=100, allow_inf_nan=False,
        description="Start position uncertainty, m (the env's start noise is +-0.1 m).")
    init_velocity_sigma: float = Field(
        0.1, gt=0, le=100, allow_inf_nan=False, description="Start velocity uncertainty, m/s.")
    init_tilt_sigma: float = Field(
        0.03, gt=0, le=3.2, allow_inf_nan=False,
        description="Start roll and pitch uncertainty, rad.")
    init_yaw_sigma: float = Field(
        0.12, gt=0, le=3.2, allow_inf_nan=False,
        description="Start yaw uncertainty, rad (the env's start noise is +-0.1 rad).")
    init_accel_bias_sigma: float = Field(
        0.2, gt=0, le=100, allow_inf_nan=False,
        description="Prior accelerometer bias uncertainty, m/s^2.")
    init_gyro_bias_sigma: float = Field(
        0.02, gt=0, le=10, allow_inf_nan=False,
        description="Prior gyro bias uncertainty, rad/s.")
    pixel_sigma: float = Field(
        1.5, gt=0, le=100, allow_inf_nan=False,
        description="Corner measurement noise, px (a detector's error, each axis).")
    robust_kernel: Literal["huber", "cauchy"] = Field(
        "cauchy", description="Reweighting of a corner by its normalized residual (the "
        "Mahalanobis distance of its pixel residual under the innovation covariance): "
        "'huber' (weight min(1, k/d)) or 'cauchy' (weight 1/(1 + (d/k)^2), which lets a "
        "wild outlier go to no weight).")
    kernel_scale: float = Field(
        3.0, gt=0, le=100, allow_inf_nan=False,
        description="k of the robust kernel, in standard deviations.")
    outlier_gate: float = Field(
        30.0, gt=0, allow_inf_nan=False,
        description="A corner whose normalized residual exceeds this gets no weight at all.")
    min_corners: int = Field(
        2, ge=1, le=8, description="Corners a frame needs to be used (two or more fix the "
        "pose together with the IMU's gravity).")
    iterations: int = Field(
        2, ge=1, le=10, description="Gauss-Newton iterations of each corner update "
        "(iterated EKF; 1: a plain EKF update).")
    gyro_end_weight: float | None = Field(
        None, ge=0, le=1, allow_inf_nan=False,
        description="Weight of a control period's end gyro reading in the mean body rate "
        "the filter integrates over it (the start reading gets the rest). None: from the "
        "drone's first-order rate loop (its rate_gain: 0.53-0.56 for the racer at 50 Hz), "
        "0.5 for other rate controllers. At racing rates a 50 Hz point-sampled gyro is the "
        "filter's largest error; this weighting halves it on circle-8 (docs/estimation.md).")
    tilt_deg: float | None = Field(
        None, ge=-90, le=90, description="Camera up-tilt the filter assumes, deg (None: "
        "[env.camera] tilt_deg).")
    fx: float | None = Field(None, gt=0, description="Focal length u, px (None: the camera's).")
    fy: float | None = Field(None, gt=0, description="Focal length v, px (None: the camera's).")
    cx: float | None = Field(None, gt=0, description="Principal point u, px (None: camera's).")
    cy: float | None = Field(None, gt=0, description="Principal point v, px (None: camera's).")
    latency: float | None = Field(
        None, ge=0, le=1, description="Capture-to-arrival delay the filter compensates, s "
        "(None: [env.camera] latency). A frame is applied at its capture time: the filter "
        "keeps the states and IMU samples of the last latency + 1 control periods and "
        "re-propagates after the update.")
