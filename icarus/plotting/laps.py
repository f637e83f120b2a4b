"""Lap pictures: top and side views of flights coloured by speed, the optimal lap, the
worst tracks of a many-track evaluation, and an animated episode (GIF)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..evaluation import fmt

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.colors import Normalize

    from ..evaluation import EpisodeResult
    from ..tracks import Track

from .common import (
    CMAP,
    CRASH_COLORS,
    DEFAULT_DT,
    GATE_COLOR,
    OPENING_COLOR,
    _check_image_path,
    _pyplot,
)


def _paths(results: Sequence[EpisodeResult]) -> list[np.ndarray]:
    return [np.asarray(r.path, dtype=np.float64).reshape(-1, 3) for r in results]


def _speeds(path: np.ndarray, dt: float) -> np.ndarray:
    """Speed along each segment of a path of positions sampled every ``dt`` s."""
    if len(path) < 2:
        return np.zeros(0)
    return np.linalg.norm(np.diff(path, axis=0), axis=1) / dt


def _missed_gate(result: EpisodeResult, num_gates: int) -> int | None:
    """Index of the gate an unfinished episode was flying towards, else None."""
    if result.success:
        return None
    return (result.start_gate + result.gates_passed) % num_gates


def _view_limits(track: Track, paths: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the gates, the start and the flown paths, clipped to the arena."""
    pts = [np.array([g.position for g in track.gates]), np.array([track.start_position])]
    pts += [p for p in paths if len(p)]
    allp = np.concatenate(pts)
    allp = allp[np.isfinite(allp).all(axis=1)]
    pad = max(g.outer_half for g in track.gates) + 0.5
    lo = np.maximum(allp.min(axis=0) - pad, np.asarray(track.arena_min) - 0.2)
    hi = np.minimum(allp.max(axis=0) + pad, np.asarray(track.arena_max) + 0.2)
    lo[2] = -0.3  # a strip of ground
    return lo, hi


# --- drawing --------------------------------------------------------------------------


def _draw_hover_target(ax: Axes, track: Track, axes_ij: tuple[int, int]) -> bool:
    """A hover track's gate is a target point, not an obstacle: a star. False otherwise."""
    if track.task != "hover":
        return False
    c = track.gates[0].position
    ax.plot(c[axes_ij[0]], c[axes_ij[1]], marker="*", color="crimson", ms=14, mec="black",
            mew=0.5, zorder=6, ls="none")
    ax.annotate("target", (c[axes_ij[0]], c[axes_ij[1]]), xytext=(8, 6),
                textcoords="offset points", fontsize=8, color="crimson", zorder=6)
    return True


def _draw_gate(ax: Axes, gate, view: tuple[int, int]) -> None:
    """A gate projected onto the view's plane: the frame (outer square) and the opening,
    as the corners of its own, possibly leaning, axes fall. Seen edge-on, both are lines."""
    from matplotlib.patches import Polygon

    i, j = view
    outer = gate.corners(gate.outer_half)[:, [i, j]]
    inner = gate.corners()[:, [i, j]]
    ax.add_patch(Polygon(outer, closed=True, facecolor=GATE_COLOR, edgecolor=GATE_COLOR,
                         lw=3.0, alpha=0.75, zorder=3, joinstyle="miter"))
    ax.add_patch(Polygon(inner, closed=True, facecolor="white", edgecolor=OPENING_COLOR,
                         lw=1.2, zorder=3))
    normal = gate.normal[[i, j]]
    if np.linalg.norm(normal) > 0.2:
        c = np.asarray(gate.position)[[i, j]]
        tip = c + (0.35 + 0.35 * gate.size) * normal
        ax.annotate("", xy=(tip[0], tip[1]), xytext=(c[0], c[1]),
                    arrowprops={"arrowstyle": "->", "color": GATE_COLOR, "lw": 1.0}, zorder=4)


def _draw_gates_top(ax: Axes, track: Track, label: bool = True) -> None:
    """Each gate as seen from above: frame, opening, an arrow along its normal."""
    if _draw_hover_target(ax, track, (0, 1)):
        return
    for i, g in enumerate(track.gates):
        _draw_gate(ax, g, (0, 1))
        if label:
            off = np.asarray(g.position) - (g.outer_half + 0.35) * g.axes[1]
            ax.text(off[0], off[1], str(i), fontsize=7, color=GATE_COLOR, ha="center",
                    va="center", zorder=4)


def _draw_gates_side(ax: Axes, track: Track, label: bool = True) -> None:
    """Each gate projected onto the x-z plane: the frame band and the opening inside it."""
    if _draw_hover_target(ax, track, (0, 2)):
        return
    for g in track.gates:
        _draw_gate(ax, g, (0, 2))
    if label:  # gates that project onto one spot share one label ("2,6")
        spots: dict[tuple[float, float], list[int]] = {}
        for i, g in enumerate(track.gates):
            key = (round(g.position[0], 1), round(g.position[2] + g.extent()[2], 1))
            spots.setdefault(key, []).append(i)
        for (x, z_top), ids in spots.items():
            ax.text(x, z_top + 0.15, ",".join(map(str, ids)), fontsize=7, color=GATE_COLOR,
                    ha="center", va="bottom", zorder=4)


def _speed_collection(points: np.ndarray, speeds: np.ndarray, norm: Normalize, lw: float = 1.2,
                      alpha: float = 0.85):
    from matplotlib.collections import LineCollection

    segments = np.stack([points[:-1], points[1:]], axis=1)
    lc = LineCollection(segments, cmap=CMAP, norm=norm, linewidths=lw, alpha=alpha, zorder=2)
    lc.set_array(speeds)
    return lc


def _setup_views(plt, track: Track, paths: list[np.ndarray], width: float, dpi: int,
                 max_height: float = 10.0, legend_rows: int = 0):
    """Top-down view above the side view on one x scale, both true to scale, and a colorbar.

    The axes are placed by hand (in inches) so the figure is exactly as tall as
    the two views need: no empty bands around fixed-aspect axes.
    """
    lo, hi = _view_limits(track, paths)
    span = np.maximum(hi - lo, 1.0)
    left, right, top_m, bottom, gap = 0.75, 1.05, 0.75, 0.5 + 0.22 * legend_rows, 0.6
    axes_w = width - left - right
    scale = axes_w / span[0]  # inches per metre
    if top_m + bottom + gap + scale * (span[1] + span[2]) > max_height:
        scale = (max_height - top_m - bottom - gap) / (span[1] + span[2])
        axes_w = scale * span[0]
    h_top, h_side = scale * span[1], scale * span[2]
    height = top_m + bottom + gap + h_top + h_side
    fig = plt.figure(figsize=(width, height), dpi=dpi)
    x0 = left + (width - left - right - axes_w) / 2
    side = fig.add_axes((x0 / width, bottom / height, axes_w / width, h_side / height))
    top = fig.add_axes((x0 / width, (bottom + h_side + gap) / height, axes_w / width,
                        h_top / height))
    cax = fig.add_axes(((x0 + axes_w + 0.15) / width, bottom / height, 0.15 / width,
                        (h_top + h_side + gap) / height))
    top.set_ylabel("y (m)")
    top.set_title("top-down", fontsize=9, loc="left")
    side.set_xlabel("x (m)")
    side.set_ylabel("z (m)")
    side.set_title("side (looking along +y)", fontsize=9, loc="left")
    for ax in (top, side):
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.tick_params(labelsize=8)
        ax.set_xlim(lo[0], lo[0] + span[0])
    top.set_ylim(lo[1], lo[1] + span[1])
    side.set_ylim(lo[2], lo[2] + span[2])
    side.axhspan(lo[2] - 1.0, 0.0, color="#c8b89a", alpha=0.5, zorder=0)  # the ground
    return fig, top, side, cax


def headline(report: dict[str, Any]) -> str:
    """The report's key numbers as two title lines."""
    m = report.get("metrics", {})
    first = (f"{report.get('policy', '?')} on {report.get('track', '?')} "
             f"({report.get('backend', '?')}), {report.get('episodes', '?')} episodes, "
             f"seed {report.get('seed', '?')}")
    second = (f"success {fmt(m.get('success_rate_pct'), '.0f', ' %')}  |  "
              f"crash {fmt(m.get('crash_rate_pct'), '.0f', ' %')}  |  "
              f"gates {fmt(m.get('gates_completed_pct'), '.0f', ' %')}  |  "
              f"lap avg {fmt(m.get('avg_lap_time'), '.2f', ' s')}, "
              f"best {fmt(m.get('best_lap_time'), '.2f', ' s')}  |  "
              f"speed at gates {fmt(m.get('avg_speed_at_gates'), '.1f', ' m/s')}")
    return first + "\n" + second


def plot_laps(
    track: Track,
    results: Sequence[EpisodeResult],
    report: dict[str, Any],
    path: Path,
    dt: float = DEFAULT_DT,
    dpi: int = 100,
    optimal: dict[str, Any] | None = None,
) -> Path:
    """Top-down and side views of ``track`` with every path in ``results``; a PNG at ``path``.

    ``results`` need recorded paths (``evaluate(..., record_paths=True)``);
    ``dt`` is the time between recorded positions (1 / control_hz). ``optimal``
    (``{"position": (K, 3), "comparison": optimal_comparison(...)}``) overlays the optimal
    path, dashed, and writes at each gate the time the pilot lost on the segment to it.
    """
    path = _check_image_path(path, (".png",), "plot")
    if results and not any(len(r.path) for r in results):
        raise ValueError("plot_laps needs paths: evaluate with record_paths=True")
    plt = _pyplot()
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    paths = _paths(results)
    speeds = [_speeds(p, dt) for p in paths]
    finite = np.concatenate([s[np.isfinite(s)] for s in speeds] + [np.zeros(1)])
    vmax = max(float(np.percentile(finite, 99.5)), 1.0)
    norm = Normalize(vmin=0.0, vmax=vmax)

    crashes = [(r.crash_cause, p[-1]) for r, p in zip(results, paths, strict=True)
               if r.crash_cause != "none" and len(p)]
    counts = Counter(cause for cause, _ in crashes)
    timeouts = [p[-1] for r, p in zip(results, paths, strict=True)
                if not r.success and r.crash_cause == "none" and len(p)]
    missed = Counter(m for r in results if (m := _missed_gate(r, track.num_gates)) is not None
                     ) if track.task == "race" else Counter()
    n_legend = ((2 if track.task == "hover" else 3) + len(counts) + bool(timeouts)
                + bool(missed) + (optimal is not None))
    legend_cols = min(n_legend, 6)
    legend_rows = math.ceil(n_legend / legend_cols)

    # the views fit the optimal path too (a faster line can swing wider than the flights)
    shown = paths + ([np.asarray(optimal["position"])] if optimal is not None else [])
    fig, top, side, cax = _setup_views(plt, track, shown, 10.0, dpi, legend_rows=legend_rows)
    _draw_gates_top(top, track)
    _draw_gates_side(side, track)
    sp = track.start_position
    for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
        ax.plot(sp[i], sp[j], marker="^", color="black", ms=6, zorder=5, ls="none")
    lw = 1.2 if len(paths) <= 20 else 0.6
    alpha = 0.85 if len(paths) <= 20 else 0.4
    for p, s in zip(paths, speeds, strict=True):
        if len(p) < 2:
            continue
        top.add_collection(_speed_collection(p[:, [0, 1]], s, norm, lw, alpha))
        side.add_collection(_speed_collection(p[:, [0, 2]], s, norm, lw, alpha))

    # crashes: an x where each crashed episode ended, coloured by its cause
    legend: list[Line2D] = [Line2D([], [], marker="^", color="black", ls="none", label="start")]
    annotate = len(crashes) <= 8
    for cause, end in crashes:
        color = CRASH_COLORS.get(cause, "red")
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            ax.plot(end[i], end[j], marker="x", color=color, ms=8, mew=2, zorder=6, ls="none")
            if annotate:
                ax.annotate(cause, (end[i], end[j]), xytext=(4, 4), textcoords="offset points",
                            fontsize=7, color=color, zorder=6)
    for cause, n in counts.items():
        legend.append(Line2D([], [], marker="x", color=CRASH_COLORS.get(cause, "red"), mew=2,
                             ls="none", label=f"crash: {cause} ({n})"))

    # time-outs: a small square where an episode ran out of time
    for end in timeouts:
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            ax.plot(end[i], end[j], marker="s", mfc="none", mec="black", ms=5, zorder=6,
                    ls="none")
    if timeouts:
        legend.append(Line2D([], [], marker="s", mfc="none", mec="black", ls="none",
                             label=f"time limit ({len(timeouts)})"))

    # missed gates: a red ring around the gate an unfinished episode never passed
    for gate_index, n in sorted(missed.items()):
        g = track.gates[gate_index]
        c = g.position
        r_ring = g.outer_half + 0.3
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            ax.add_patch(plt.Circle((c[i], c[j]), r_ring, fill=False, ec="red", lw=1.2,
                                    ls="--", zorder=5))
            ax.annotate(f"missed \u00d7{n}", (c[i], c[j] - r_ring), xytext=(0, -3),
                        textcoords="offset points", fontsize=7, color="red", ha="center",
                        va="top", zorder=6)
    if missed:
        legend.append(Line2D([], [], marker="o", mfc="none", mec="red", ls="none",
                             label=f"missed gate ({sum(missed.values())} episodes)"))
    if optimal is not None:
        best = np.asarray(optimal["position"])
        for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
            ax.plot(best[:, i], best[:, j], ls="--", color="black", lw=1.2, zorder=4)
        lost = optimal["comparison"].get("time_lost")
        for k, value in enumerate(lost or []):
            c = track.gates[k % track.num_gates].position
            top.annotate(f"{value:+.2f} s", (c[0], c[1]), xytext=(6, -10),
                         textcoords="offset points", fontsize=7, color="black", zorder=7)
        legend.append(Line2D([], [], ls="--", color="black", lw=1.2,
                             label="optimal (time lost per segment)"))
    if track.task == "hover":
        legend.append(Line2D([], [], marker="*", color="crimson", mec="black", mew=0.5, ms=10,
                             ls="none", label="hover target"))
    else:
        legend.append(Line2D([], [], color=GATE_COLOR, lw=4, label="gate frame"))
        legend.append(Line2D([], [], color=OPENING_COLOR, lw=1.5, label="gate opening"))

    assert len(legend) == n_legend
    box = side.get_position()
    fig.legend(handles=legend, fontsize=8, loc="lower center", ncols=legend_cols,
               bbox_to_anchor=(box.x0 + box.width / 2, 0.0), frameon=False)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=CMAP)
    fig.colorbar(sm, cax=cax, label="speed (m/s)")
    fig.suptitle(headline(report), fontsize=10, y=1.0 - 0.08 / fig.get_figheight())
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def plot_optimal(track: Track, result: Any, path: Path, width: float = 10.0,
                 dpi: int = 100) -> None:
    """The time-optimal path (``icarus.optimal.OptimalResult``) in both views, coloured by
    speed, with the gates and the lap's figures in the title (``icarus optimal --plot``)."""
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    path = _check_image_path(path, (".png",), "--plot")
    plt = _pyplot()
    pos = np.asarray(result.position)
    speed = np.linalg.norm(np.asarray(result.velocity), axis=1)
    fig, top, side, cax = _setup_views(plt, track, [pos], width, dpi)
    norm = Normalize(0.0, max(float(speed.max()), 1e-3))
    seg_speed = 0.5 * (speed[1:] + speed[:-1])
    _draw_gates_top(top, track)
    _draw_gates_side(side, track)
    top.add_collection(_speed_collection(pos[:, :2], seg_speed, norm, lw=2.0))
    side.add_collection(_speed_collection(pos[:, [0, 2]], seg_speed, norm, lw=2.0))
    for ax, ij in ((top, (0, 1)), (side, (0, 2))):
        ax.plot(track.start_position[ij[0]], track.start_position[ij[1]], marker="^",
                color="black", ms=7, zorder=5, ls="none")
    fig.colorbar(ScalarMappable(norm=norm, cmap=CMAP), cax=cax, label="speed (m/s)")
    fig.suptitle(f"time-optimal lap of {track.name} for {result.drone} ({result.model}): "
                 f"{result.lap_time:.3f} s, peak {result.peak_speed:.1f} m/s, solved in "
                 f"{result.solve_time:.1f} s ({result.status})", fontsize=10)
    fig.savefig(path)
    plt.close(fig)


def plot_worst_tracks(tracks: Sequence[Track], results: Sequence[EpisodeResult],
                      report: dict[str, Any], path: Path, count: int = 6,
                      dt: float = DEFAULT_DT) -> list[int]:
    """Top views of the ``count`` tracks the pilot did worst on (smallest share of gates
    passed), each with its flight coloured by speed and its crash marked; returns their
    indices. ``results[k]`` flew ``tracks[k]`` (an evaluation over many tracks)."""
    from matplotlib.colors import Normalize

    path = _check_image_path(path, (".png",), "--plot")
    plt = _pyplot()
    order = sorted(range(len(results)), key=lambda k: (
        results[k].success, results[k].gates_passed / max(1, results[k].gates_to_pass)))
    chosen = order[:count]
    cols = min(3, len(chosen))
    rows = math.ceil(len(chosen) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 4.4 * rows + 0.8), dpi=100,
                             squeeze=False)
    paths = _paths([results[k] for k in chosen])
    top = max((float(_speeds(p, dt).max()) for p in paths if len(p) > 1), default=1.0)
    norm = Normalize(0.0, max(top, 1e-3))
    for ax in axes.ravel()[len(chosen):]:
        ax.axis("off")
    for ax, k, p in zip(axes.ravel(), chosen, paths, strict=False):
        track, r = tracks[k], results[k]
        _draw_gates_top(ax, track)
        if len(p) > 1:
            ax.add_collection(_speed_collection(p[:, :2], _speeds(p, dt), norm))
            if r.crash_cause != "none":
                ax.plot(p[-1, 0], p[-1, 1], marker="x", ms=9, mew=2.5, ls="none",
                        color=CRASH_COLORS.get(r.crash_cause, "red"), zorder=5)
        ax.plot(*track.start_position[:2], marker="^", color="black", ms=7, zorder=5)
        lo, hi = _view_limits(track, [p])
        half = 0.5 * float(max(hi[0] - lo[0], hi[1] - lo[1]))  # a square view, equal axes
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal")
        ax.set_title(f"{track.name}: {r.gates_passed}/{r.gates_to_pass} gates, "
                     f"{'done' if r.success else r.crash_cause}", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(f"worst {len(chosen)} tracks\n{headline(report)}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return chosen


def animate_episode(
    track: Track,
    result: EpisodeResult,
    report: dict[str, Any],
    path: Path,
    dt: float = DEFAULT_DT,
    fps: int = 12,
    dpi: int = 64,
    max_frames: int = 240,
) -> Path:
    """An animated GIF of one episode: the two views of ``plot_laps``, the drone flying."""
    path = _check_image_path(path, (".gif",), "video")
    points = np.asarray(result.path, dtype=np.float64).reshape(-1, 3)
    if len(points) < 2:
        raise ValueError("animate_episode needs a recorded path: evaluate with record_paths=True")
    plt = _pyplot()
    from matplotlib.colors import Normalize
    from PIL import Image

    speeds = _speeds(points, dt)
    norm = Normalize(vmin=0.0, vmax=max(float(np.nanmax(speeds)), 1.0))
    fig, top, side, cax = _setup_views(plt, track, [points], 9.0, dpi)
    _draw_gates_top(top, track)
    _draw_gates_side(side, track)
    for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
        ax.plot(points[:, i], points[:, j], color="#bbbbbb", lw=0.6, zorder=1)  # where it goes
    sm = plt.cm.ScalarMappable(norm=norm, cmap=CMAP)
    fig.colorbar(sm, cax=cax, label="speed (m/s)")
    outcome = ("completed" if result.success else
               f"crashed: {result.crash_cause}" if result.crash_cause != "none" else "timed out")
    title = (f"{report.get('policy', '?')} on {track.name} ({report.get('backend', '?')}): "
             f"{result.gates_passed}/{result.gates_to_pass} gates, {outcome}")
    fig.suptitle(title + "\n ", fontsize=10, y=1.0 - 0.08 / fig.get_figheight())
    fig.canvas.draw()  # render the static picture once
    background = fig.canvas.copy_from_bbox(fig.bbox)

    seg = np.stack([points[:-1], points[1:]], axis=1)
    trail_top = _speed_collection(seg[:1, 0, [0, 1]].repeat(2, 0), speeds[:1], norm, 1.8, 1.0)
    trail_side = _speed_collection(seg[:1, 0, [0, 2]].repeat(2, 0), speeds[:1], norm, 1.8, 1.0)
    top.add_collection(trail_top)
    side.add_collection(trail_side)
    (dot_top,) = top.plot([], [], "o", color="crimson", ms=6, zorder=7)
    (dot_side,) = side.plot([], [], "o", color="crimson", ms=6, zorder=7)
    clock = fig.text(0.5, 1.0, "", ha="center", va="top", fontsize=9)
    renderer = fig.canvas.get_renderer()
    # the clock sits on the title's second (blank) line
    title_box = fig._suptitle.get_window_extent(renderer)
    clock.set_position((0.5, (title_box.y0 + title_box.height * 0.45) / fig.bbox.height))

    step = max(1, round(1.0 / (fps * dt)))
    frames_idx = list(range(1, len(points), step))
    if frames_idx[-1] != len(points) - 1:
        frames_idx.append(len(points) - 1)
    if len(frames_idx) > max_frames:  # long episodes: fewer, evenly spread frames
        frames_idx = [int(k) for k in np.linspace(1, len(points) - 1, max_frames)]
    rgb_frames: list[np.ndarray] = []
    for k in frames_idx:
        fig.canvas.restore_region(background)
        trail_top.set_segments(seg[:k, :, [0, 1]])
        trail_side.set_segments(seg[:k, :, [0, 2]])
        trail_top.set_array(speeds[:k])
        trail_side.set_array(speeds[:k])
        dot_top.set_data([points[k, 0]], [points[k, 1]])
        dot_side.set_data([points[k, 0]], [points[k, 2]])
        clock.set_text(f"t = {k * dt:5.2f} s   speed {speeds[k - 1]:4.1f} m/s")
        for artist in (trail_top, dot_top):
            top.draw_artist(artist)
        for artist in (trail_side, dot_side):
            side.draw_artist(artist)
        fig.draw_artist(clock)
        rgb_frames.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    # one palette for all frames (from the last, which shows the whole trail): smaller GIFs
    palette = Image.fromarray(rgb_frames[-1]).quantize(colors=96)
    frames = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE)
              for f in rgb_frames]
    durations = [int(1000 * step * dt)] * len(frames)
    durations[-1] = 1500  # hold the last frame
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=durations, loop=0,
                   optimize=False)
    return path


# --- learning curves ------------------------------------------------------------------
