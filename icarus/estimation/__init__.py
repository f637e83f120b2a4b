"""State estimation without pose: an error-state Kalman filter on the IMU and the pixels of
gate corners against a gate map (docs/estimation.md).

- ``config``: ``EstimatorConfig`` (``[env.estimator]``), every figure the filter assumes;
- ``eskf``: the filter as functions of batched arrays (``predict``, ``corner_update``);
- ``filter``: ``GateCornerESKF``, the filter with its clock and latency history;
- ``gate_map``: gate corners in the world and which gates a frame shows;
- ``observer``: ``EstimatingObserver``, a state observation built on the estimate
  (``[env] state_source = "estimate"``);
- ``metrics``: the estimator's errors against the truth (``metrics.estimator``).
"""

from .config import EstimatorConfig
from .filter import GateCornerESKF

__all__ = ["EstimatorConfig", "GateCornerESKF"]
