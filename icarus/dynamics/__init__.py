"""The drone model every engine backend shares, in layers.

    CTBR command -> latency queue -> rate controller (first-order or PID)
      -> mixer (clipping or airmode) -> motors (lag up/down, idle floor, limit)
      -> body thrust and torque, plus aerodynamic drag in the body frame

``DroneDynamics`` runs the whole chain for a batch of drones at the physics
rate and hands the engine a world-frame force and torque per drone; the
engine only integrates rigid bodies. Each layer is a small module of pure
functions (or a class holding its per-drone state): ``latency``, ``rate``,
``mixer``, ``motors``, ``drag``. ``reference`` integrates the same model
with a plain numpy rigid body: the expectation the conformance checks hold
a backend to. See docs/drones.md.
"""

from .batch import DroneBatch
from .model import DroneDynamics

__all__ = ["DroneBatch", "DroneDynamics"]
