"""Learning curves: a run's scalars (TensorBoard event files, else its progress CSVs) as
one PNG of panels, smoothed, with the curriculum's stage changes marked."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import IcarusUserError

if TYPE_CHECKING:
    from matplotlib.axes import Axes


from .common import _check_image_path, _pyplot

PANELS: list[tuple[str, list[str], str]] = [
    ("success and crash rate", ["race/success_rate", "race/crash_rate"], "fraction of episodes"),
    ("gates passed per episode", ["race/gates_passed_mean"], "gates"),
    ("episode reward", ["rollout/ep_rew_mean"], "reward"),
    ("episode length", ["rollout/ep_len_mean"], "steps"),
    ("speed at gates", ["race/avg_speed_at_gates"], "m/s"),
    ("learning rate", ["train/learning_rate"], "learning rate"),
    ("reward components", ["reward/*"], "reward per episode"),  # drawn full width, last
]
WIDE_PANEL = "reward components"
STAGE_TAG = "curriculum/stage"
SMOOTH_ABOVE = 50  # points: longer series get a smoothed line over the raw one


def find_event_files(run_dir: Path) -> list[Path]:
    """TensorBoard event files under ``run_dir`` (any depth), oldest first."""
    run_dir = _run_directory(run_dir)
    return sorted(p for p in run_dir.rglob("events.out.tfevents.*") if p.is_file())


def _run_directory(run_dir: Path) -> Path:
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise IcarusUserError(f"run directory {run_dir} does not exist")
    if not run_dir.is_dir():
        raise IcarusUserError(f"{run_dir} is not a directory; give the run directory")
    return run_dir


def _csv_scalars(path: Path, merged: dict[str, dict[int, float]]) -> None:
    """The rows of an SB3 ``progress*.csv`` into ``merged`` (tag -> step -> value), each at
    its ``time/total_timesteps``; empty and non-numeric cells are left out."""
    import csv

    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            try:
                step = int(float(row.get("time/total_timesteps") or ""))
            except ValueError:
                continue
            for tag, cell in row.items():
                if tag is None or tag == "time/total_timesteps" or not cell:
                    continue
                try:
                    merged.setdefault(tag, {})[step] = float(cell)
                except ValueError:
                    continue


def read_scalars(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar tag of a run as (steps, values), merged over its event files, by step.

    A resumed run writes a new event file; where two files log the same step
    the later file wins. The run's CSV logs (``progress.csv``, and
    ``progress-previous.csv`` while a resumed session runs) fill in what no event file
    holds: a run kept without its event files (they are the larger part) still plots.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = find_event_files(run_dir)
    tables = sorted(p for p in Path(run_dir).rglob("progress*.csv") if p.is_file())
    if not files and not tables:
        raise IcarusUserError(
            f"{run_dir}: no TensorBoard event files (events.out.tfevents.*) or progress.csv "
            "in it or below; give the directory that `icarus train` logged to"
        )
    merged: dict[str, dict[int, float]] = {}
    for table in tables:  # first: an event file's value wins at a step both log
        _csv_scalars(table, merged)
    for file in files:
        acc = EventAccumulator(str(file), size_guidance={"scalars": 0})
        try:
            acc.Reload()
        except Exception as exc:  # a corrupt or foreign file: say which
            raise IcarusUserError(f"{file}: cannot read this event file: {exc}") from None
        for tag in acc.Tags().get("scalars", []):
            series = merged.setdefault(tag, {})
            for event in acc.Scalars(tag):
                series[int(event.step)] = float(event.value)
    out = {}
    for tag, series in merged.items():
        steps = np.array(sorted(series), dtype=np.int64)
        out[tag] = (steps, np.array([series[s] for s in steps], dtype=np.float64))
    return out


def _smooth(values: np.ndarray, weight: float) -> np.ndarray:
    """TensorBoard-style exponential moving average (debiased); NaNs are skipped."""
    out = np.empty_like(values)
    last, count = 0.0, 0
    for i, v in enumerate(values):
        if not math.isfinite(v):
            out[i] = np.nan
            continue
        count += 1
        last = weight * last + (1 - weight) * v
        out[i] = last / (1 - weight**count)
    return out


def _stage_changes(scalars: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[tuple[int, float]]:
    """(step, new stage) wherever ``curriculum/stage`` changes."""
    if STAGE_TAG not in scalars:
        return []
    steps, values = scalars[STAGE_TAG]
    return [(int(steps[i]), float(values[i])) for i in range(1, len(values))
            if values[i] != values[i - 1]]


def _panel_tags(scalars: dict[str, tuple[np.ndarray, np.ndarray]]
                ) -> list[tuple[str, list[str], str]]:
    """The panels to draw and their tags; tags without one finite value are left out."""
    plottable = {t for t, (_, v) in scalars.items() if np.isfinite(v).any()}
    panels = []
    for title, patterns, ylabel in PANELS:
        tags: list[str] = []
        for pattern in patterns:
            if pattern.endswith("/*"):
                tags += sorted(t for t in plottable if t.startswith(pattern[:-1]))
            elif pattern in plottable:
                tags.append(pattern)
        if tags:
            panels.append((title, tags, ylabel))
    if not panels:  # not an icarus run: show whatever it logged
        others = sorted(t for t in plottable if t != STAGE_TAG)[:8]
        panels = [(t, [t], "") for t in others]
    return panels


def _draw_panel(ax: Axes, scalars: dict[str, tuple[np.ndarray, np.ndarray]], title: str,
                tags: list[str], ylabel: str, stages: list[tuple[int, float]],
                smoothing: float, legend_outside: bool = False) -> None:
    from matplotlib.ticker import EngFormatter

    for tag in tags:
        steps, values = scalars[tag]
        label = tag.split("/", 1)[-1] if len(tags) > 1 else None
        if len(values) > SMOOTH_ABOVE and smoothing > 0:
            (raw,) = ax.plot(steps, values, lw=0.8, alpha=0.3)
            ax.plot(steps, _smooth(values, smoothing), lw=1.5, color=raw.get_color(),
                    label=label)
        else:
            ax.plot(steps, values, lw=1.5, marker="." if len(values) < 30 else None, ms=4,
                    label=label)
    for k, (step, stage) in enumerate(stages):
        ax.axvline(step, color="grey", ls="--", lw=0.8, zorder=0,
                   label="stage change" if k == 0 and len(tags) > 1 else None)
        ax.text(step, 0.98, f" stage {stage:g}", transform=ax.get_xaxis_transform(),
                fontsize=7, color="grey", va="top", ha="left", rotation=90)
    ax.set_title(title, fontsize=10)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.set_xlabel("timesteps", fontsize=8)
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4), useOffset=False)
    ax.tick_params(labelsize=8)
    ax.grid(True, lw=0.3, alpha=0.5)
    if ax.get_legend_handles_labels()[0]:
        if legend_outside:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        else:
            ax.legend(fontsize=7, loc="best")


def plot_learning_curves(run_dir: Path, path: Path, smoothing: float = 0.6,
                         dpi: int = 100) -> Path:
    """The learning curves of a run's TensorBoard logs as one PNG; returns ``path``.

    Panels (each only when its tags were logged): success and crash rate,
    gates passed, episode reward and length, speed at gates, learning rate,
    and every ``reward/<component>`` on one full-width panel. Curriculum stage
    changes (``curriculum/stage``) are dashed vertical lines on every panel.
    """
    path = _check_image_path(path, (".png",), "plot")
    scalars = read_scalars(run_dir)
    if not scalars:
        raise IcarusUserError(
            f"{run_dir}: the event files hold no scalars yet (has training logged anything?)"
        )
    panels = _panel_tags(scalars)
    if not panels:
        raise IcarusUserError(f"{run_dir}: no scalar with a finite value to plot")
    plt = _pyplot()

    wide = [p for p in panels if p[0] == WIDE_PANEL]
    small = [p for p in panels if p[0] != WIDE_PANEL]
    ncols = 2 if len(small) > 1 else 1
    rows_small = math.ceil(len(small) / ncols)
    nrows = rows_small + len(wide)
    fig = plt.figure(figsize=(12.0, 3.0 * nrows + 0.7), dpi=dpi, layout="constrained")
    grid = fig.add_gridspec(nrows, ncols)
    stages = _stage_changes(scalars)
    for k, (title, tags, ylabel) in enumerate(small):
        ax = fig.add_subplot(grid[k // ncols, k % ncols])
        _draw_panel(ax, scalars, title, tags, ylabel, stages, smoothing)
    for k, (title, tags, ylabel) in enumerate(wide):
        ax = fig.add_subplot(grid[rows_small + k, :])
        _draw_panel(ax, scalars, title, tags, ylabel, stages, smoothing, legend_outside=True)
    last = max(int(s[-1]) for s, _ in scalars.values() if len(s))
    name = Path(run_dir).resolve().name
    stage_note = f", {len(stages)} curriculum stage change(s)" if stages else ""
    fig.suptitle(f"learning curves: {name} ({last:,} steps{stage_note})", fontsize=11)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


