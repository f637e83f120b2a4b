"""Evaluation: fly episodes and report them.

- ``episodes``: ``evaluate`` (each episode on its own drone of one batched env),
  ``EpisodeResult``, ``summarize`` (the report users know: ``metrics.success_rate_pct``
  ...), ``write_report``;
- ``analysis``: what failed tracks and gates share, per-track columns, the time lost to
  an optimal lap;
- ``plan``: what an evaluation flies (env, tracks, provenance) and the run
  (``plan_eval``, ``run_eval``), as ``icarus eval`` does it.
"""

from .analysis import gate_analysis, optimal_comparison, per_track, track_analysis
from .episodes import MAX_BATCH, EpisodeResult, Policy, evaluate, fmt, summarize, write_report
from .plan import EvalPlan, env_config_from, plan_eval, run_eval

__all__ = [
    "MAX_BATCH", "EpisodeResult", "EvalPlan", "Policy", "env_config_from", "evaluate", "fmt",
    "gate_analysis", "optimal_comparison", "per_track", "plan_eval", "run_eval", "summarize",
    "track_analysis", "write_report",
]
