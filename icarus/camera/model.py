"""The camera model of the deployable observation: gate corners as a camera would see them.

A pinhole camera fixed to the body, looking along body +x and tilted up by ``tilt_deg``
(the competition's: 640 x 360 pixels, fx = fy = 320, principal point (320, 180), 20
degrees up, so a horizontal field of view of 90 degrees and +49.4 / -9.4 degrees about
body forward vertically). A world point ``p`` seen from a drone at ``x`` with attitude
``R`` (body to world) is at ``b = R^T (p - x)`` in the body frame (FLU), at ``t = Ry(tilt)^T
b`` in the tilted frame, and at optical coordinates (right, down, forward) ``(-t_y, -t_z,
t_x)``; it projects to ``u = fx right / forward + cx``, ``v = fy down / forward + cy``. A
corner is **visible** when it is in front of the camera (forward > 5 cm), inside the image
and not dropped; its features are ``((u - cx) / cx, (v - cy) / cy, 1)``, invisible corners
read ``(0, 0, 0)``. Pixel noise (standard deviation in pixels) and random dropouts (each
corner, each frame) model a detector.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class CameraConfig(BaseModel):
    """``[env.camera]``: the camera of the deployable observation."""

    model_config = ConfigDict(extra="forbid")

    width: int = Field(640, ge=16, le=8192, description="Image width, px.")
    height: int = Field(360, ge=16, le=8192, description="Image height, px.")
    fx: float = Field(320.0, gt=0, description="Focal length along u, px.")
    fy: float = Field(320.0, gt=0, description="Focal length along v, px.")
    cx: float = Field(320.0, gt=0, description="Principal point u, px.")
    cy: float = Field(180.0, gt=0, description="Principal point v, px.")
    tilt_deg: float = Field(20.0, ge=-90, le=90, description="Up-tilt from body forward, deg.")
    rate_hz: float = Field(30.0, gt=0, le=1000, description="Frames per second.")
    latency: float = Field(0.0, ge=0, le=1, description="Capture to observation, s.")
    pixel_noise: float = Field(0.0, ge=0, le=100, description="Corner noise std, px.")
    dropout: float = Field(0.0, ge=0, le=1, description="Chance a corner is not detected.")
    source: Literal["model", "frames"] = Field(
        "model", description="'model': the true corners projected (with pixel_noise and "
        "dropout); 'frames': rendered JPEG frames through the gate detector (icarus.camera.frames: "
        "about 40 ms a frame, for evaluation).")
    frame_depth: float = Field(0.05, gt=0, le=2, description="source = 'frames': the gate "
                               "frames' thickness, m (the competition's: 0.26).")
    jpeg_quality: int = Field(80, ge=1, le=100, description="source = 'frames': JPEG quality.")
    target: Literal["size", "tracker"] = Field(
        "size", description="source = 'frames': the target gate is the largest in view "
        "('size': 68 % of corners detected over benchmarks/detector.py's 1,000 frames) or is "
        "tracked from the last frame with the active gate index ('tracker': 50 %).")


def body_to_optical(tilt_deg: float) -> np.ndarray:
    """(3, 3) rows: the optical axes (right, down, forward) in the body frame."""
    a = math.radians(tilt_deg)
    forward = np.array([math.cos(a), 0.0, math.sin(a)])  # body x pitched up by the tilt
    up = np.array([-math.sin(a), 0.0, math.cos(a)])
    right = np.array([0.0, -1.0, 0.0])
    return np.stack([right, -up, forward])


def project(points_body: np.ndarray, camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3) body-frame points -> (..., 2) pixels (u, v) and (...,) in-view flags."""
    optical = points_body @ body_to_optical(camera.tilt_deg).T
    forward = optical[..., 2]
    ahead = forward > 0.05
    safe = np.where(ahead, forward, 1.0)
    u = camera.fx * optical[..., 0] / safe + camera.cx
    v = camera.fy * optical[..., 1] / safe + camera.cy
    inside = ahead & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    return np.stack([u, v], axis=-1), inside


def corner_features(points_body: np.ndarray, camera: CameraConfig,
                    rng: np.random.Generator | None = None) -> np.ndarray:
    """(..., 3) features (u_n, v_n, visible) of (..., 3) body-frame corners, with the
    camera's pixel noise and dropouts drawn from ``rng``."""
    uv, visible = project(points_body, camera)
    if rng is not None and camera.pixel_noise > 0:
        uv = uv + rng.normal(0.0, camera.pixel_noise, uv.shape)
    if rng is not None and camera.dropout > 0:
        visible = visible & (rng.random(visible.shape) >= camera.dropout)
    out = np.zeros(points_body.shape[:-1] + (3,))
    out[..., 0] = (uv[..., 0] - camera.cx) / camera.cx
    out[..., 1] = (uv[..., 1] - camera.cy) / camera.cy
    out[..., 2] = 1.0
    return np.where(visible[..., None], out, 0.0)
