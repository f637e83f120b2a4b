"""Signals during training: SIGINT and SIGTERM stop ``learn`` with a checkpoint."""

from __future__ import annotations

import signal
from contextlib import contextmanager
from pathlib import Path
from typing import Any


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during training: a checkpoint was saved at ``checkpoint`` first.

    ``exit_code`` is the shell's convention for the signal: 130 (SIGINT), 143 (SIGTERM)."""

    def __init__(self, checkpoint: Path, steps: int, run_dir: Path,
                 signum: int = signal.SIGINT) -> None:
        self.checkpoint, self.steps, self.run_dir = checkpoint, steps, run_dir
        self.exit_code = 128 + int(signum)
        name = signal.Signals(signum).name
        super().__init__(
            f"interrupted ({name}) at step {steps}: checkpoint saved to {checkpoint}; "
            f"continue with: icarus train --resume {run_dir}"
        )

    def __str__(self) -> str:
        return self.args[0]


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so ``learn`` stops like on Ctrl-C."""


def raise_terminated(signum, frame) -> None:
    raise Terminated()


@contextmanager
def signal_handlers(handlers: dict[int, Any]):
    """Install ``handlers`` (signal -> handler) for the block (main thread only)."""
    try:
        previous = {signum: signal.signal(signum, handler) for signum, handler in
                    handlers.items()}
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def signals_ignored():
    """No second Ctrl-C or SIGTERM while the interrupt checkpoint is being written."""
    return signal_handlers({signal.SIGINT: signal.SIG_IGN, signal.SIGTERM: signal.SIG_IGN})
