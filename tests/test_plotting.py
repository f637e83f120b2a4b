"""Pictures: lap plots, the animated flight and learning curves are valid, sized, not blank."""

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from icarus import make_env
from icarus.cli import app
from icarus.errors import IcarusUserError
from icarus.evaluation import EpisodeResult, evaluate, summarize
from icarus.plotting import animate_episode, plot_laps, plot_learning_curves, read_scalars
from icarus.policies.loader import load_policy
from icarus.tracks import get_track

runner = CliRunner()


def _check_image(path, fmt: str, width: int | None = None) -> Image.Image:
    """A readable image of format ``fmt``, ``width`` px wide, with real content on it."""
    image = path if isinstance(path, Image.Image) else Image.open(path)
    assert image.format == fmt
    if width is not None:
        assert image.size[0] == width
    assert 200 <= image.size[1] <= 2000
    rgb = np.asarray(image.convert("RGB"), dtype=np.int16)
    ink = (np.abs(rgb - 255).sum(axis=2) > 30).mean()  # share of pixels that are not white
    assert 0.02 < ink < 0.9, f"{path} looks blank or flooded ({ink:.3f} inked)"
    colourful = (rgb.max(axis=2) - rgb.min(axis=2) > 60).mean()  # paths, colorbar, markers
    assert colourful > 0.005, f"{path} has no coloured content"
    return image


@pytest.fixture(scope="module")
def flown():
    track = get_track("straight-3")
    results = evaluate(
        lambda n: make_env("mujoco", track, num_envs=n, seed=0),
        lambda env: load_policy("scripted", env),
        episodes=3, seed=0, record_paths=True,
    )
    report = summarize(results, {"policy": "scripted", "backend": "mujoco",
                                 "track": track.name, "seed": 0})
    return track, results, report


def test_lap_plot_of_a_short_run(tmp_path, flown):
    track, results, report = flown
    assert all(len(r.path) > 10 for r in results)
    out = plot_laps(track, results, report, tmp_path / "laps.png")
    _check_image(out, "PNG", width=1000)


def test_lap_plot_marks_crashes_missed_gates_and_timeouts(tmp_path, flown):
    track, results, report = flown
    good = results[0]
    half = good.path[: len(good.path) // 2]
    crashed = EpisodeResult(gates_passed=1, gates_to_pass=3, success=False,
                            crash_cause="gate_frame", lap_time=None, episode_time=2.0,
                            speed_at_gates=[3.0], reward=1.0, start_gate=0, path=half)
    timed_out = EpisodeResult(gates_passed=0, gates_to_pass=3, success=False, crash_cause="none",
                              lap_time=None, episode_time=1.0, speed_at_gates=[], reward=0.0,
                              start_gate=0, path=good.path[:20])
    mixed = [good, crashed, timed_out]
    out = plot_laps(track, mixed, summarize(mixed, {"policy": "test"}), tmp_path / "mixed.png")
    _check_image(out, "PNG", width=1000)
    with pytest.raises(ValueError, match="record_paths"):
        plot_laps(track, [EpisodeResult(0, 3, False, "ground", None, 0.1, [], 0.0, 0)], report,
                  tmp_path / "nopath.png")
    with pytest.raises(IcarusUserError, match=".png"):
        plot_laps(track, results, report, tmp_path / "laps.jpg")


def test_lap_plot_of_a_hover_track(tmp_path):
    track = get_track("hover")
    z = np.linspace(0.5, 1.5, 100)
    path = np.stack([0.02 * np.sin(5 * z), np.zeros_like(z), z], axis=1).tolist()
    hovered = [EpisodeResult(0, 1, True, "none", None, 20.0, [], 5.0, 0, path=path)]
    out = plot_laps(track, hovered, summarize(hovered, {"track": "hover"}),
                    tmp_path / "hover.png")
    _check_image(out, "PNG", width=1000)


def test_animation_of_one_episode(tmp_path, flown):
    track, results, report = flown
    out = animate_episode(track, results[0], report, tmp_path / "flight.gif")
    image = _check_image(out, "GIF")
    assert image.n_frames >= 10
    image.seek(image.n_frames - 1)  # the last frame shows the whole flight
    _check_image(image, "GIF")
    with pytest.raises(IcarusUserError, match=".gif"):
        animate_episode(track, results[0], report, tmp_path / "flight.mp4")


def test_eval_plot_and_video_options(tmp_path):
    plot, video = tmp_path / "laps.png", tmp_path / "sub" / "flight.gif"
    result = runner.invoke(app, ["eval", "--track", "straight-3", "--episodes", "2",
                                 "--plot", str(plot), "--video", str(video), "--video-episode",
                                 "1", "--quiet"])
    assert result.exit_code == 0, result.output
    assert result.stdout == ""  # --quiet: no table, no progress, no notes
    _check_image(plot, "PNG", width=1000)
    _check_image(video, "GIF")


def _write_run(run_dir, steps=60, stages=(0, 20, 40)):
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(run_dir / "tb"))
    for k in range(steps):
        step = 2048 * (k + 1)
        progress = k / steps
        writer.add_scalar("race/success_rate", min(1.0, 1.5 * progress), step)
        writer.add_scalar("race/crash_rate", max(0.0, 1.0 - 1.5 * progress), step)
        writer.add_scalar("race/gates_passed_mean", 3 * progress, step)
        writer.add_scalar("race/avg_speed_at_gates", float("nan") if k < 5 else 4 * progress,
                          step)
        writer.add_scalar("rollout/ep_rew_mean", -10 + 20 * progress + np.sin(k), step)
        writer.add_scalar("reward/progress", 5 * progress, step)
        writer.add_scalar("reward/crash", -10 * (1 - progress), step)
        writer.add_scalar("reward/gate_pass", 3 * progress, step)
        writer.add_scalar("train/learning_rate", 3e-4 * (1 - 0.5 * progress), step)
        writer.add_scalar("curriculum/stage", sum(k >= s for s in stages) - 1, step)
    writer.close()


def test_learning_curves_from_event_files(tmp_path):
    run = tmp_path / "run"
    _write_run(run)
    scalars = read_scalars(run)
    assert len(scalars["race/success_rate"][0]) == 60
    result = runner.invoke(app, ["plot", str(run)])
    assert result.exit_code == 0, result.output
    _check_image(run / "learning_curves.png", "PNG", width=1200)
    out = plot_learning_curves(run, tmp_path / "short.png")  # also with few points
    _check_image(out, "PNG", width=1200)


def test_learning_curves_from_progress_csv_alone_and_events_win_where_both_log(tmp_path):
    """A run kept without its event files (benchmarks/generalist-tanh-run) plots from its
    progress CSVs; where an event file logs the same step, its value is the one read."""
    import csv

    run = tmp_path / "kept"
    (run / "tb").mkdir(parents=True)
    tags = ["time/total_timesteps", "rollout/success_rate", "race/avg_speed_at_gates",
            "race/crash_rate", "rollout/ep_rew_mean", "race/gates_passed_mean"]
    for name, steps in (("progress-previous.csv", range(0, 30)),
                        ("progress.csv", range(30, 60))):
        with open(run / "tb" / name, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(tags)
            for k in steps:  # a gap: no speed before the first gate passage
                writer.writerow([1000 * k, k / 60, "" if k < 5 else 7.0 + np.sin(k),
                                 1 - k / 60, 10 * np.cos(k / 9), k / 10])
    scalars = read_scalars(run)
    steps, values = scalars["rollout/success_rate"]
    assert len(steps) == 60 and steps[-1] == 59_000 and values[59] == pytest.approx(59 / 60)
    assert len(scalars["race/avg_speed_at_gates"][0]) == 55
    assert "time/total_timesteps" not in scalars
    _check_image(plot_learning_curves(run, tmp_path / "kept.png"), "PNG", width=1200)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run / "tb"))
    writer.add_scalar("rollout/success_rate", 0.5, 59_000)
    writer.close()
    assert read_scalars(run)["rollout/success_rate"][1][59] == 0.5


def test_learning_curves_errors(tmp_path):
    with pytest.raises(IcarusUserError, match="does not exist"):
        plot_learning_curves(tmp_path / "nope", tmp_path / "x.png")
    (tmp_path / "empty").mkdir()
    with pytest.raises(IcarusUserError, match="no TensorBoard event files .* or progress.csv"):
        plot_learning_curves(tmp_path / "empty", tmp_path / "x.png")
    proc = subprocess.run([sys.executable, "-m", "icarus.cli", "plot", str(tmp_path / "empty")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "no TensorBoard event files" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_lap_plot_views_fit_the_optimal_path(tmp_path, flown, monkeypatch):
    """An optimal path that swings wider than the flown ones (here 3.5 m to the side and
    2.5 m above the gates) stays inside both views, as the flights do."""
    import icarus.plotting.laps as plotting

    track, results, report = flown
    views = []
    real = plotting._setup_views

    def setup(*args, **kwargs):
        views.append(real(*args, **kwargs))
        return views[-1]

    monkeypatch.setattr(plotting, "_setup_views", setup)
    gates = np.array([g.position for g in track.gates])
    wide = np.linspace(gates[0], gates[-1], 50) + np.array([0.0, 3.5, 2.5])  # in the arena
    flights = np.concatenate([r.path for r in results])
    assert wide[:, 1].max() > flights[:, 1].max() + 2.5  # outside the flights' box
    optimal = {"position": wide, "comparison": {"time_lost": [0.1, 0.2, 0.3]}}
    out = plot_laps(track, results, report, tmp_path / "optimal.png", optimal=optimal)
    _check_image(out, "PNG", width=1000)
    _, top, side, _ = views[-1]
    for ax, (i, j) in ((top, (0, 1)), (side, (0, 2))):
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        assert x0 <= wide[:, i].min() and wide[:, i].max() <= x1
        assert y0 <= wide[:, j].min() and wide[:, j].max() <= y1
