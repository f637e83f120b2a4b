"""Terminal progress bars (rich) for long commands, with ETA; off for ``--quiet``.

``with progress_bar(total, "evaluating", disable=quiet) as advance: ...``
gives a callback ``advance(n=1)`` to call as work finishes (episodes for
``icarus eval``, timesteps for training). The bar goes to stderr so that
stdout stays clean for reports and ``--json`` output.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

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
