"""Aerodynamic drag: mass-normalized, per body axis, linear plus quadratic.

    a_drag = -(drag_linear * v_b + drag_quadratic * |v_b| * v_b)

elementwise on the body-frame velocity ``v_b`` (FLU): each axis has its own
coefficients (a racer is draggier face-on than edge-on). No wind: ``v_b`` is
the velocity relative to still air.
"""

from __future__ import annotations

import numpy as np


def drag_accel_body(velocity_body: np.ndarray, linear: np.ndarray,
                    quadratic: np.ndarray) -> np.ndarray:
    """(N, 3) drag acceleration in the body frame, m/s^2."""
    return -(linear + quadratic * np.abs(velocity_body)) * velocity_body
