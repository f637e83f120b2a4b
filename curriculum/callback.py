"""``CurriculumCallback``: promote through gate-count stages on success.

Stages are tracks of one family with growing gate counts (``straight-3 ->
straight-5 -> straight-10``). The callback reads each finished episode's
``success`` from the per-env ``info`` the env adapter emits and cuts the
stage's episodes into **non-overlapping** windows of ``window`` episodes. A
window passes when its success rate reaches ``threshold``; the stage is
passed after ``confirm`` passing windows in a row, and promotes at the end of
the current rollout (never in the middle of one, so a rollout holds one
track).

Why not "the last ``window`` episodes reach ``threshold``" after every
episode: with 256 drones finishing episodes all the time, a sliding window is
tested thousands of times and crosses the threshold by luck (a policy with a
true success of 0.70 was promoted within 2,000 episodes with probability
1.00). With non-overlapping windows of 50 at 0.8 and ``confirm = 3``, a true
0.70 is promoted within 2,000 episodes with probability about 0.016, a true
0.60 never seen promoted, and a true 0.90 is promoted after 150 episodes in
the median and within 250 in 99 % of runs (``tests/test_curriculum.py``
checks these by simulation). On promotion:

- the env adapter switches track through its explicit ``set_track`` method
  and resets, and the model's last observation is replaced by the reset one;
- the learning rate is multiplied by ``lr_decay``. SB3 recomputes the
  optimizer's rate from ``model.lr_schedule`` at every update, so the factor
  lives in the schedule (``ScaledSchedule``); scaling ``model.learning_rate``
  would change nothing.

``state_dict`` / ``load_state_dict`` carry the stage and the counters
through checkpoints, so ``icarus train --resume`` continues the curriculum.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from icarus.errors import IcarusUserError
from icarus.policies.sb3.ppo import ScaledSchedule


class CurriculumCallback(BaseCallback):
    """Promote ``stages`` (track names) after ``confirm`` consecutive non-overlapping windows
    of ``window`` episodes whose success rate reaches ``threshold``."""

    def __init__(self, stages: list[str], window: int = 50, threshold: float = 0.8,
                 lr_decay: float = 0.7, confirm: int = 3, verbose: int = 0):
        super().__init__(verbose)
        if not stages:
            raise ValueError("CurriculumCallback needs at least one stage")
        self.stages = list(stages)
        self.window = int(window)
        self.threshold = float(threshold)
        self.lr_decay = float(lr_decay)
        self.confirm = int(confirm)
        self.stage = 0
        self.passed_windows = 0  # passing non-overlapping windows in a row, this stage
        self.lr_factor = 1.0
        self.recent: deque[bool] = deque(maxlen=self.window)
        self.stage_episodes = 0
        self.total_episodes = 0
        self.promotions: list[dict[str, Any]] = []  # {"step", "stage", "track"}
        self.pending = False

    # --- what the trainer and tests use ------------------------------------------------------

    @property
    def track(self) -> str:
        """The track of the current stage."""
        return self.stages[self.stage]

    @property
    def success_rate(self) -> float | None:
        """Success rate of the window being filled (None before its first episode)."""
        return float(np.mean(self.recent)) if self.recent else None

    @property
    def final_stage(self) -> bool:
        return self.stage == len(self.stages) - 1

    @property
    def stage_passed(self) -> bool:
        """The current stage has met the promotion criterion."""
        return self.passed_windows >= self.confirm

    def record_episodes(self, successes: Any) -> None:
        """Count finished episodes of the current stage (an iterable of bools)."""
        for success in successes:
            self.recent.append(bool(success))
            self.stage_episodes += 1
            self.total_episodes += 1
            if len(self.recent) == self.window:  # a window is complete: judge it, start anew
                passed = sum(self.recent) >= self.threshold * self.window - 1e-9
                self.passed_windows = self.passed_windows + 1 if passed else 0
                self.recent.clear()
        if not self.final_stage and self.stage_passed:
            self.pending = True

    def promote(self) -> None:
        """Go to the next stage now: new track, reset, learning rate x ``lr_decay``."""
        self.stage += 1
        self.lr_factor *= self.lr_decay
        self.recent.clear()
        self.passed_windows = 0
        self.stage_episodes = 0
        self.pending = False
        step = int(self.model.num_timesteps) if self.model is not None else 0
        self.promotions.append({"step": step, "stage": self.stage, "track": self.track})
        self._apply_track()
        self._apply_lr_factor()
        if self.verbose:
            print(f"curriculum: promoted to stage {self.stage} ({self.track}) at step {step}")

    def state_dict(self) -> dict[str, Any]:
        return {
            "stages": self.stages,
            "stage": self.stage,
            "lr_factor": self.lr_factor,
            "recent": [bool(x) for x in self.recent],
            "passed_windows": self.passed_windows,
            "stage_episodes": self.stage_episodes,
            "total_episodes": self.total_episodes,
            "promotions": self.promotions,
            "pending": self.pending,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if list(state["stages"]) != self.stages:
            raise IcarusUserError(
                f"curriculum stages changed: the checkpoint has {state['stages']}, the config "
                f"{self.stages}; resume with the run's own [curriculum] stages"
            )
        self.stage = int(state["stage"])
        self.lr_factor = float(state["lr_factor"])
        self.recent = deque((bool(x) for x in state["recent"]), maxlen=self.window)
        self.passed_windows = int(state.get("passed_windows", 0))
        self.stage_episodes = int(state["stage_episodes"])
        self.total_episodes = int(state["total_episodes"])
        self.promotions = list(state["promotions"])
        self.pending = bool(state.get("pending", False))

    # --- SB3 hooks ---------------------------------------------------------------------------

    def _on_training_start(self) -> None:
        self._apply_lr_factor()
        if self.training_env.env_method("track_name")[0] != self.track:
            self._apply_track()

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", ())
        dones = self.locals.get("dones")
        if dones is not None and np.any(dones):
            self.record_episodes(
                infos[i]["success"] for i in np.flatnonzero(dones) if "success" in infos[i]
            )
        return True

    def _on_rollout_end(self) -> None:
        if self.pending:
            self.promote()
        self.logger.record("curriculum/stage", self.stage)
        self.logger.record("curriculum/gates", int(self.track.rpartition("-")[2] or 0)
                           if self.track.rpartition("-")[2].isdigit() else 0)
        if self.success_rate is not None:
            self.logger.record("curriculum/success_rate_window", self.success_rate)
        self.logger.record("curriculum/passed_windows", self.passed_windows)

    # --- internals ---------------------------------------------------------------------------

    def _apply_track(self) -> None:
        env = self.training_env
        env.env_method("set_track", self.track)
        self.model._last_obs = env.reset()
        self.model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)

    def _apply_lr_factor(self) -> None:
        schedule = self.model.learning_rate
        if not isinstance(schedule, ScaledSchedule):  # a float, e.g. a hand-built PPO
            schedule = ScaledSchedule(float(self.model.lr_schedule(1.0)))
            self.model.learning_rate = schedule
        schedule.factor = self.lr_factor
        self.model.lr_schedule = schedule
