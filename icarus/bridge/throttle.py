"""The map between the normalized throttle a simulator takes (0..1) and its thrust.

MAVLink's SET_ATTITUDE_TARGET carries thrust "normalized 0..1"; how the simulator turns
it into force is its own. A linear map (thrust = throttle x full thrust) is the default;
one team found a hover throttle (0.27) that a linear map of its full-throttle figure does
not give (0.19, second-hand: docs/competition.md), so the map may be a curve. Two ways to
describe it, shared by the ``mavlink`` client and ``icarus sim-server``:

- **hover throttle** ``h``: a power curve ``fraction = throttle ** k`` through the hover
  point, ``k = ln(g / a_max) / ln(h)`` (``a_max``: the drone's full-throttle specific
  thrust), so full throttle stays full thrust and ``h`` holds the drone up;
- **table**: ``[[throttle, fraction], ...]`` points, joined linearly (``(0, 0)`` and
  ``(1, 1)`` added when missing), strictly increasing in both.

``fraction`` is the thrust as a share of full throttle's (``a / a_max``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import IcarusUserError
from ..state import GRAVITY


class ThrottleCurve:
    """Thrust fraction <-> throttle, both in [0, 1], monotone (see the module docstring)."""

    def __init__(self, exponent: float = 1.0, table: Sequence[Sequence[float]] | None = None):
        self.exponent = float(exponent)
        self.table: np.ndarray | None = None
        if table is not None:
            points = sorted((float(t), float(f)) for t, f in table)
            if not points or points[0][0] > 0.0:
                points.insert(0, (0.0, 0.0))
            if points[-1][0] < 1.0:
                points.append((1.0, 1.0))
            arr = np.array(points)
            if (not np.isfinite(arr).all() or (arr < 0).any() or (arr > 1).any()
                    or (np.diff(arr, axis=0) <= 0).any()):
                raise IcarusUserError(
                    f"throttle table {[list(p) for p in table]}: give [throttle, thrust "
                    "fraction] pairs in [0, 1], both strictly increasing")
            self.table = arr

    @classmethod
    def build(cls, max_collective_accel: float, hover_throttle: float | None = None,
              table: Sequence[Sequence[float]] | None = None) -> ThrottleCurve:
        """From the options: a table, a hover throttle, or neither (linear)."""
        if table is not None and hover_throttle is not None:
            raise IcarusUserError("give a hover throttle or a throttle table, not both")
        if table is not None:
            return cls(table=table)
        if hover_throttle is None:
            return cls()
        if not 0.0 < hover_throttle < 1.0:
            raise IcarusUserError(f"hover throttle {hover_throttle}: use a value in (0, 1)")
        fraction = GRAVITY / max_collective_accel
        if not 0.0 < fraction < 1.0:
            raise IcarusUserError(f"hover throttle {hover_throttle}: the drone cannot hover "
                                  f"(full thrust {max_collective_accel:.2f} m/s^2)")
        return cls(exponent=math.log(fraction) / math.log(hover_throttle))

    @property
    def linear(self) -> bool:
        return self.table is None and self.exponent == 1.0

    def fraction(self, throttle: float) -> float:
        """The thrust fraction a throttle gives."""
        t = min(max(float(throttle), 0.0), 1.0)
        if self.table is not None:
            return float(np.interp(t, self.table[:, 0], self.table[:, 1]))
        return t ** self.exponent

    def throttle(self, fraction: float) -> float:
        """The throttle that gives a thrust fraction (the inverse of ``fraction``)."""
        f = min(max(float(fraction), 0.0), 1.0)
        if self.table is not None:
            return float(np.interp(f, self.table[:, 1], self.table[:, 0]))
        return f ** (1.0 / self.exponent)

    def describe(self) -> str:
        if self.table is not None:
            return f"table {self.table.round(3).tolist()}"
        return "linear" if self.linear else f"power {self.exponent:.3f}"
