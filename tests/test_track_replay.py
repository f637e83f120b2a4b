"""Failed-track replay of generated tracks: the buffer's rules, the draws, the env's info,
the learning-progress sampler leaving replays out, the checkpoint state and bad values."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from icarus import make_env
from icarus.config import load_run_config
from icarus.curriculum.tracks import LearningProgressCallback
from icarus.errors import IcarusUserError
from icarus.tracks.source import GeneratedTracks


def _source(replay: float = 0.5, size: int = 3, levels: int = 2) -> GeneratedTracks:
    return GeneratedTracks(seeds=(0, 50), levels=levels, replay=replay, replay_size=size)


def _finish(source: GeneratedTracks, *episodes: tuple[int, int, bool]) -> None:
    """Report finished episodes as (level, seed, success)."""
    levels, seeds, ok = (np.array(x) for x in zip(*episodes, strict=True))
    source.finished(seeds, levels, ok)


def test_the_buffer_keeps_the_newest_failures_and_drops_a_finished_track():
    source = _source(size=3)
    _finish(source, (0, 1, False), (1, 2, False), (0, 3, True))
    assert source.failed_tracks == [(0, 1), (1, 2)]  # a success is not kept
    _finish(source, (0, 1, False))  # failed again: now the newest
    assert source.failed_tracks == [(1, 2), (0, 1)]
    _finish(source, (1, 4, False), (0, 5, False))  # past 3 entries: the oldest leaves
    assert source.failed_tracks == [(0, 1), (1, 4), (0, 5)]
    _finish(source, (1, 4, True))  # finished on a replay: it leaves
    assert source.failed_tracks == [(0, 1), (0, 5)]
    off = _source(replay=0.0)
    _finish(off, (0, 1, False))
    assert off.failed_tracks == []


def test_draws_replay_the_failed_tracks_at_the_replay_share():
    source = _source(replay=0.6, size=8)
    _finish(source, (0, 7, False), (1, 9, False))
    got = source.draw(2000, np.random.default_rng(0))
    share = got.replayed.mean()
    assert abs(share - 0.6) < 0.04, share
    replayed = set(zip(got.levels[got.replayed].tolist(), got.ids[got.replayed].tolist(),
                       strict=True))
    assert replayed == {(0, 7), (1, 9)}
    i = int(np.flatnonzero(got.replayed)[0])
    assert got.tracks[i] is source.track(int(got.levels[i]), int(got.ids[i]))
    assert got.replayed.dtype == bool


def test_without_replay_the_draws_are_those_of_a_source_without_it():
    """replay = 0 (or an empty buffer) takes nothing more from the env's track stream."""
    plain, off, empty = GeneratedTracks(seeds=(0, 50), levels=2), _source(0.0), _source(0.5)
    _finish(off, (0, 1, False))
    draws = [s.draw(64, np.random.default_rng(3)) for s in (plain, off, empty)]
    for d in draws[1:]:
        assert (d.ids == draws[0].ids).all() and (d.levels == draws[0].levels).all()
        assert not d.replayed.any()


def test_the_env_reports_replays_and_feeds_the_buffer():
    source = GeneratedTracks(seeds=(0, 40), replay=0.5, replay_size=64)
    env = make_env("mujoco", source, num_envs=16, seed=0, episode_time=0.4)
    env.reset(seed=0)
    seen_replay = False
    for _ in range(200):  # an untrained hover-thrust pilot does not finish a track in 0.4 s
        _, _, term, trunc, info = env.step(np.zeros((16, 4), np.float32))
        assert info["track_replay"].dtype == bool
        done = term | trunc
        if done.any():
            assert not info["success"][done].any()
        restarted = np.flatnonzero(done)
        new = env.race.track_replay[restarted]  # the envs that restarted, on their new tracks
        for i in restarted[new]:
            assert (0, int(env.race.track_id[i])) in source.failed_tracks  # drawn after it
        seen_replay |= bool(info["track_replay"].any())
    assert source.failed_tracks and seen_replay


def test_learning_progress_leaves_replayed_episodes_out():
    lp = LearningProgressCallback(2)
    lp.locals = {"infos": [{"track_level": 1, "success": False, "track_replay": True},
                           {"track_level": 1, "success": True, "track_replay": False},
                           {"track_level": 0, "success": True}]}
    lp._on_step()
    assert lp.seen.tolist() == [1, 1] and lp.slow[1] == 1.0


def test_the_buffer_survives_a_checkpoint_round_trip():
    from icarus.policies.sb3.vecenv import RaceVecEnv

    source = _source(size=4)
    _finish(source, (0, 1, False), (1, 2, False), (1, 3, False))
    venv = RaceVecEnv(make_env("mujoco", source, num_envs=2, seed=0))
    state = json.loads(json.dumps(venv.track_replay_state()))
    fresh = _source(size=2)
    RaceVecEnv(make_env("mujoco", fresh, num_envs=2, seed=0)).load_track_replay(state)
    assert fresh.failed_tracks == [(1, 2), (1, 3)]  # the newest that fit
    fixed = RaceVecEnv(make_env("mujoco", "straight-3", num_envs=2, seed=0))
    assert fixed.track_replay_state() is None


@pytest.mark.parametrize("replay, size, match", [(1.0, 8, "replay = 1.0"),
                                                 (-0.1, 8, "replay = -0.1"),
                                                 (0.3, 0, "replay_size = 0")])
def test_bad_replay_settings_are_refused_by_name(replay, size, match, tmp_path: Path):
    with pytest.raises(IcarusUserError, match=match):
        GeneratedTracks(replay=replay, replay_size=size)
    config = tmp_path / "bad.toml"
    config.write_text(f'[train]\ntrack = "generated"\n[tracks]\nreplay = {replay}\n'
                      f"replay_size = {size}\n")
    with pytest.raises(IcarusUserError, match="replay"):
        load_run_config(config)
