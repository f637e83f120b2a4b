"""The training callbacks' episode statistics: per rollout for TensorBoard, over a running
window of episodes for the progress bar."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from stable_baselines3.common.logger import Logger

from icarus.training.callbacks import ProgressCallback, RaceMetricsCallback


def _finish(callback: RaceMetricsCallback, outcomes: list[tuple[bool, int]]) -> None:
    """Feed one step in which every env finishes an episode with (success, gates)."""
    infos = [{"gates_passed": g, "success": s, "crash_cause": "none" if s else "gate",
              "speed": 5.0, "reward_components": {}} for s, g in outcomes]
    callback.locals = {"dones": np.ones(len(outcomes), bool), "infos": infos}
    callback._on_step()


def _metrics(window: int) -> RaceMetricsCallback:
    callback = RaceMetricsCallback(window=window)
    callback.model = SimpleNamespace(logger=Logger(folder=None, output_formats=[]))
    return callback


def test_recent_rates_span_rollouts_and_forget_the_oldest():
    callback = _metrics(window=4)
    assert np.isnan(callback.recent_success) and callback.recent_episodes == 0
    _finish(callback, [(True, 3), (True, 3)])
    callback._on_rollout_end()
    _finish(callback, [(False, 1)])
    callback._on_rollout_end()
    # the rollout's own rate is the last rollout's alone; the window holds both
    assert callback.last["race/success_rate"] == 0.0
    assert callback.recent_success == pytest.approx(2 / 3)
    assert callback.recent_gates == pytest.approx(7 / 3)
    _finish(callback, [(False, 0), (False, 0)])  # five episodes: the first drops out
    assert callback.recent_episodes == 4
    assert callback.recent_success == pytest.approx(1 / 4)
    assert callback.recent_gates == pytest.approx(4 / 4)


def test_progress_bar_shows_the_window():
    metrics = _metrics(window=10)
    bar = ProgressCallback(100, metrics)
    assert bar._description() == "-"
    _finish(metrics, [(True, 3), (False, 2)])
    metrics._on_rollout_end()
    _finish(metrics, [(False, 0)])
    metrics._on_rollout_end()
    assert bar._description() == "success 33% gates 1.67 (last 3 episodes)"


def test_a_promotion_starts_the_window_afresh():
    """After a curriculum promotion the bar's rate is over the new stage's episodes only."""
    metrics = _metrics(window=10)
    curriculum = SimpleNamespace(stage=0, track="straight-3")
    bar = ProgressCallback(100, metrics, curriculum)
    bar.model = SimpleNamespace(num_timesteps=0)
    bar._progress, bar._task, bar._t0, bar._s0 = SimpleNamespace(update=lambda *a, **k: None), \
        0, 0.0, 0
    _finish(metrics, [(True, 3), (True, 3)])
    bar._on_rollout_end()
    assert metrics.recent_episodes == 2  # no promotion: the window keeps them
    curriculum.stage, curriculum.track = 1, "straight-5"
    bar._on_rollout_end()
    assert metrics.recent_episodes == 0 and bar._description() == "stage 1 straight-5"
    _finish(metrics, [(False, 1)])
    bar._on_rollout_end()
    assert bar._description() == "stage 1 straight-5 success 0% gates 1.00 (last 1 episodes)"


def test_window_must_hold_an_episode():
    with pytest.raises(ValueError, match="window = 0"):
        RaceMetricsCallback(window=0)
