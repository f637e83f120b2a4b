"""What every picture shares: matplotlib on Agg, checked output paths, colours."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import IcarusUserError

if TYPE_CHECKING:

    pass

DEFAULT_DT = 1.0 / 50.0  # s between recorded positions (the default control rate)
GATE_COLOR = "#444444"
OPENING_COLOR = "#1f77b4"
CRASH_COLORS = {
    "ground": "#d62728",
    "gate_frame": "#ff7f0e",
    "out_of_arena": "#9467bd",
    "non_finite_state": "#8c564b",
}
CMAP = "viridis"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _check_image_path(path: Path, suffixes: Sequence[str], what: str) -> Path:
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise IcarusUserError(
            f"{what} {path}: unsupported file type {path.suffix or '(none)'!r}; "
            f"use {' or '.join(suffixes)}"
        )
    if path.exists() and path.is_dir():
        raise IcarusUserError(f"{what} {path} is a directory; give a file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


# --- geometry -------------------------------------------------------------------------


