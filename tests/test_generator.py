"""The procedural generator: seeded, within its parameters, every track valid and feasible."""

import math

import numpy as np
import pytest

from icarus.config import load_run_config
from icarus.errors import IcarusUserError
from icarus.tracks import Track, get_track
from icarus.tracks.generator import (
    GenerationStats,
    GeneratorConfig,
    _approach_clear,
    _feasibility_limits,
    _feasible,
    _line_flies,
    generate,
    generated_tracks,
    seed_overlap,
    track_features,
)


def test_one_name_is_one_track_across_generator_configs():
    """``gen-seedS`` stays the default config's track (the name get_track builds and the
    shipped reports use); any other config's tracks, a curriculum level's included, carry
    a digest of their settings, so two configs never share a name."""
    from icarus.tracks.generator import generated_track_name
    from icarus.tracks.source import GeneratedTracks

    gentle = GeneratorConfig(max_turn_deg=45.0)
    assert generate(seed=7)[0].name == "gen-seed7"
    assert generated_track_name(None, 7) == "gen-seed7"
    other = generate(gentle, seed=7)[0]
    assert other != generate(seed=7)[0]
    assert other.name.startswith("gen-") and other.name.endswith("-seed7")
    assert other.name != "gen-seed7"
    assert generate(GeneratorConfig(max_turn_deg=60.0), seed=7)[0].name != other.name
    assert generate(GeneratorConfig(max_turn_deg=45.0), seed=7)[0].name == other.name
    # a run's source: the top level of a non-default config, and the levels below
    top = GeneratedTracks(gentle, seeds=(7, 8)).track(0, 7)
    assert top.name == other.name and top == other
    default_levels = GeneratedTracks(seeds=(7, 8), levels=3)
    assert default_levels.track(2, 7).name == "gen-seed7"
    assert default_levels.track(2, 7) == get_track("gen-seed7")
    names = {default_levels.track(k, 7).name for k in range(3)}
    assert len(names) == 3
    assert default_levels.track(0, 7).name == generate(GeneratorConfig().level(0, 3), 7)[0].name
    with pytest.raises(IcarusUserError, match=r"other than the default.*gen-seed7"):
        get_track(other.name)


def test_a_seed_always_gives_the_same_track():
    assert generate(seed=7)[0] == generate(seed=7)[0]
    assert generate(seed=7)[0] != generate(seed=8)[0]
    assert get_track("gen-seed7") == generate(seed=7)[0]


@pytest.mark.parametrize("level", [0, 2, 4])
def test_every_generated_track_passes_every_check(level):
    config = GeneratorConfig().level(level, 5)
    limits = _feasibility_limits(config)
    stats = GenerationStats()
    tracks = generated_tracks(config, 100, 60, stats)
    assert stats.tracks == 60 and stats.draws >= 60
    for t in tracks:
        Track.model_validate(t.model_dump())  # the TOML validation
        assert config.gates[0] <= t.num_gates <= config.gates[1]
        assert _approach_clear(t, config.approach) and _line_flies(t)
        assert _feasible(t, limits, config.min_speed)
        g0 = t.gates[0]
        assert (np.subtract(t.start_position, g0.position) @ g0.normal) <= -config.start_clearance
        for g in t.gates:
            assert config.gate_size[0] <= g.size <= config.gate_size[1]
            assert abs(g.roll) <= math.radians(config.max_lean_deg) + 1e-9
        f = track_features(t)
        assert f["climb_m"] <= config.max_climb + 1e-9
        assert f["max_turn_deg"] <= config.max_turn_deg + 1e-6 or f["split_s"] > 0
        lo, hi = np.array(t.arena_min), np.array(t.arena_max)
        assert (hi[:2] - lo[:2] == config.arena).all()


def test_the_default_difficulty_has_what_the_issue_lists():
    """Over 300 tracks: 3-20 gates, sharp turns, climbs, split-S, leaning and small gates,
    headings and places all over the arena."""
    tracks = generated_tracks(None, 0, 300)
    feats = [track_features(t) for t in tracks]
    gates = [t.num_gates for t in tracks]
    assert min(gates) == 3 and max(gates) == 20
    assert max(f["max_turn_deg"] for f in feats) > 80
    assert max(f["climb_m"] for f in feats) > 8
    assert sum(f["split_s"] > 0 for f in feats) > 30
    assert max(f["max_lean_deg"] for f in feats) > 25
    assert min(f["min_gate_size_m"] for f in feats) < 0.85
    starts = np.array([t.start_position[:2] for t in tracks])
    assert starts.min() < -30 and starts.max() > 30
    yaws = np.mod([t.start_yaw for t in tracks], 2 * math.pi)
    assert np.histogram(yaws, bins=4, range=(0, 2 * math.pi))[0].min() > 40


def test_level_zero_is_gentle():
    easy = generated_tracks(GeneratorConfig().level(0, 5), 0, 50)
    feats = [track_features(t) for t in easy]
    assert max(t.num_gates for t in easy) <= 5
    assert max(f["max_turn_deg"] for f in feats) <= 30 + 1e-6
    assert all(f["split_s"] == 0 and f["max_lean_deg"] == 0 for f in feats)


def test_feasibility_follows_the_drone():
    """A weak drone rejects more draws for infeasible turns than the racer."""
    strong, weak = GenerationStats(), GenerationStats()
    generated_tracks(GeneratorConfig(), 0, 40, strong)
    generated_tracks(GeneratorConfig(drone="crazyflie", min_speed=6.0), 0, 40, weak)
    assert weak.rejected["feasible"] > strong.rejected["feasible"]


def test_bad_generator_settings_are_one_line_errors(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[train]\ntrack = "generated"\n[tracks.generator]\ngates = [12, 4]\n')
    with pytest.raises(IcarusUserError, match=r"gates.*low <= high.*\[12, 4\]"):
        load_run_config(path)
    path.write_text('[tracks]\nseeds = [5, 5]\n')
    with pytest.raises(IcarusUserError, match=r"seeds"):
        load_run_config(path)
    path.write_text('[train]\ntrack = "generated"\n[curriculum]\nenabled = true\n')
    with pytest.raises(IcarusUserError, match="do not combine"):
        load_run_config(path)


def test_seed_overlap_is_named():
    assert seed_overlap((1_000_000, 1_001_000), (0, 20_000)) is None
    assert "overlap" in seed_overlap((19_990, 20_990), (0, 20_000))
    assert "10 shared" in seed_overlap((19_990, 20_990), (0, 20_000))


def test_gate_features_follow_the_geometry():
    """Per gate: the leg from the previous gate (the start for gate 0), the turns in and
    out, the signed climb, size and lean, and both gates of a split-S pair flagged."""
    from icarus.tracks.generator import gate_features, is_reversal

    tracks = generated_tracks(None, 0, 200)
    split = next(t for t in tracks if any(is_reversal(a, b) for a, b in
                                          zip(t.gates, t.gates[1:], strict=False)))
    for t in (tracks[0], split):
        feats = gate_features(t)
        assert len(feats) == t.num_gates
        points = [np.asarray(t.start_position)] + [np.asarray(g.position) for g in t.gates]
        for k, (f, g) in enumerate(zip(feats, t.gates, strict=True)):
            assert f["leg_m"] == pytest.approx(np.linalg.norm(points[k + 1] - points[k]))
            assert f["climb_m"] == pytest.approx(points[k + 1][2] - points[k][2])
            assert f["size_m"] == g.size
            assert 0.0 <= f["turn_in_deg"] <= 180.0
            if k > 0:  # the turn out of one gate is the turn into the next
                assert feats[k - 1]["turn_out_deg"] == pytest.approx(f["turn_in_deg"])
        assert math.isnan(feats[-1]["turn_out_deg"])  # one lap: nothing after the last gate
    pairs = [k for k in range(split.num_gates - 1)
             if is_reversal(split.gates[k], split.gates[k + 1])]
    flagged = {k for k, f in enumerate(gate_features(split)) if f["split_s"]}
    assert flagged == {j for k in pairs for j in (k, k + 1)}
    for k in pairs:
        assert gate_features(split)[k + 1]["turn_in_deg"] > 120.0  # the reversal


def test_gate_analysis_counts_attempts_and_the_gate_lost():
    """Every gate flown towards is an attempt; a failed episode loses the gate it was
    heading for (from its start gate on)."""
    from icarus.evaluation import EpisodeResult, gate_analysis

    def result(passed, to_pass, success, start=0, cause="gate_frame"):
        return EpisodeResult(gates_passed=passed, gates_to_pass=to_pass, success=success,
                             crash_cause="none" if success else cause, lap_time=None,
                             episode_time=1.0, speed_at_gates=[], reward=0.0,
                             start_gate=start)

    gates = [{"size_m": s, "split_s": f} for s, f in ((0.8, 0.0), (1.0, 1.0), (1.5, 0.0))]
    results = [result(3, 3, True),  # 3 attempts, none lost
               result(1, 3, False),  # passed gate 0, lost gate 1
               result(0, 2, False, start=1, cause="none")]  # from gate 1: lost it (timeout)
    out = gate_analysis(results, [gates] * 3)
    assert (out["attempts"], out["losses"]) == (3 + 2 + 1, 2)
    assert out["loss_pct"] == pytest.approx(100 * 2 / 6)
    size = out["features"]["size_m"]
    assert size["failed_mean"] == pytest.approx(1.0)  # both losses at gate 1
    assert size["completed_mean"] == pytest.approx((0.8 + 1.0 + 1.5 + 0.8) / 4)
    flag = out["features"]["split_s"]  # two values: grouped by value, not by quartile
    assert flag["values"] == [0.0, 1.0] and "quartile_edges" not in flag
    assert flag["failure_pct_by_quartile"] == [0.0, pytest.approx(200 / 3), None, None]
    # a feature that does not apply (NaN) leaves those attempts out of its row alone
    for g, turn in zip(gates, (10.0, 20.0, math.nan), strict=True):
        g["turn_out_deg"] = turn
    out = gate_analysis(results, [gates] * 3)
    assert out["features"]["turn_out_deg"]["completed_mean"] == pytest.approx(40 / 3)
    assert out["features"]["turn_out_deg"]["values"] == [10.0, 20.0]
    assert out["features"]["size_m"]["completed_mean"] == pytest.approx(4.1 / 4)
    assert gate_analysis([], [])["attempts"] == 0
