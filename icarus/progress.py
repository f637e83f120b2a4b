"""Terminal progress bars (rich) for long commands, with ETA; off for ``--quiet``.

``with progress_bar(total, "training", disable=quiet) as advance: ...`` gives
a callback ``advance(n=1)`` to call as work finishes (timesteps, say).
``eval_progress`` is the bar of ``icarus eval``: it moves with simulated time
as well as finished episodes. Bars go to stderr, so stdout stays clean for
reports, and vanish when done (the summary table follows).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


@contextmanager
def progress_bar(total: int, description: str, disable: bool = False,
                 console: Console | None = None) -> Iterator[Callable[[int], None]]:
    """A progress bar of ``total`` units; yields ``advance(n=1)``."""
    if disable:
        yield lambda n=1: None
        return
    progress = Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=console or Console(stderr=True),
        transient=True,
    )
    with progress:
        task = progress.add_task(description, total=total)
        yield lambda n=1: progress.advance(task, n)


class _CountingPolicy:
    """A policy that reports each call (one control step) and otherwise is the policy."""

    def __init__(self, policy: Any, on_step: Callable[[], None]) -> None:
        self._policy = policy
        self._on_step = on_step

    def __call__(self, obs):
        self._on_step()
        return self._policy(obs)

    def __getattr__(self, name: str) -> Any:  # reset, observation normalization ...
        return getattr(self._policy, name)


class EvalProgress:
    """Progress of an evaluation in simulated time, so the bar moves within a round.

    ``evaluate`` flies up to ``max_batch`` episodes at once, and they tend to end
    together; counting finished episodes alone would leave the bar at 0 until
    the end. Each round is worth ``episode_time`` on the bar: it advances one
    control period per policy call and jumps to the round's end when its last
    episode finishes. The text shows finished episodes.
    """

    def __init__(self, progress: Progress | None, task: Any, episodes: int, max_batch: int,
                 episode_time: float, control_dt: float) -> None:
        self._progress, self._task = progress, task
        self._episodes, self._batch = episodes, max_batch
        self._T, self._dt = episode_time, control_dt
        self._round, self._steps, self._done = -1, 0, 0

    def _show(self) -> None:
        if self._progress is None:
            return
        in_round = min(self._steps * self._dt, self._T)
        round_end = min((self._round + 1) * self._batch, self._episodes)
        if self._done >= round_end:
            in_round = self._T
        self._progress.update(self._task, completed=self._round * self._T + in_round,
                              episodes=f"{self._done}/{self._episodes} episodes")

    def _step(self) -> None:
        self._steps += 1
        if self._steps % 5 == 0:
            self._show()

    def track_policy(self, policy: Any) -> Any:
        """Wrap the policy of a new round (what ``evaluate``'s policy_factory returns)."""
        self._round += 1
        self._steps = 0
        return _CountingPolicy(policy, self._step)

    def episode_done(self, n: int = 1) -> None:
        """``evaluate``'s ``progress`` callback."""
        self._done += n
        self._show()


@contextmanager
def eval_progress(episodes: int, max_batch: int, episode_time: float, control_dt: float,
                  disable: bool = False, console: Console | None = None
                  ) -> Iterator[EvalProgress]:
    """A progress bar with ETA for ``evaluate``; yields an ``EvalProgress``."""
    rounds = -(-episodes // max_batch)
    if disable:
        yield EvalProgress(None, None, episodes, max_batch, episode_time, control_dt)
        return
    progress = Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[episodes]}"),
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        console=console or Console(stderr=True),
        transient=True,
    )
    with progress:
        task = progress.add_task("evaluating", total=rounds * episode_time,
                                 episodes=f"0/{episodes} episodes")
        yield EvalProgress(progress, task, episodes, max_batch, episode_time, control_dt)
