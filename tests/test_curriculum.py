"""CurriculumCallback: promotion on windowed success, LR decay through the schedule, state."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from icarus import make_env
from icarus.config import CurriculumConfig, TrainConfig, load_run_config
from icarus.curriculum.callback import CurriculumCallback
from icarus.errors import IcarusUserError
from icarus.policies.sb3.ppo import build_ppo
from icarus.policies.sb3.vecenv import RaceVecEnv

STAGES = ["straight-3", "straight-5", "straight-10"]


def _model(lr: float = 1e-3):
    venv = RaceVecEnv(make_env("mujoco", STAGES[0], num_envs=4, seed=0, episode_time=0.5))
    train = TrainConfig(num_envs=4, n_steps=16, batch_size=32, n_epochs=1, learning_rate=lr)
    model = build_ppo(venv, train)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def _callback(model) -> CurriculumCallback:
    cb = CurriculumCallback(STAGES, window=50, threshold=0.8, lr_decay=0.7)
    cb.init_callback(model)
    return cb


def test_promotion_from_synthetic_episode_results() -> None:
    model = _model()
    cb = _callback(model)
    cb.record_episodes([True] * 49)
    assert not cb.pending and cb.passed_windows == 0, "judged before the window was full"
    cb.record_episodes([True])  # window 1: 50/50
    cb.record_episodes([False] * 11 + [True] * 39)  # window 2: 39/50 = 0.78 fails
    assert cb.passed_windows == 0 and not cb.pending
    cb.record_episodes([False] * 10 + [True] * 40)  # exactly 0.8 passes ...
    cb.record_episodes([True] * 50)
    assert cb.passed_windows == 2 and not cb.pending  # ... but 2 in a row are not 3
    cb.record_episodes([True] * 49)
    assert not cb.pending  # the third window is not complete
    cb.record_episodes([True])
    assert cb.pending
    cb.on_rollout_end()
    assert cb.stage == 1 and cb.track == "straight-5"
    assert model.env.env_method("track_name")[0] == "straight-5"
    assert cb.lr_factor == pytest.approx(0.7)
    assert len(cb.recent) == 0 and cb.stage_episodes == 0 and cb.passed_windows == 0
    cb.record_episodes([True] * 150)
    cb.on_rollout_end()
    assert cb.track == "straight-10" and cb.lr_factor == pytest.approx(0.49)
    cb.record_episodes([True] * 150)
    cb.on_rollout_end()
    assert cb.stage == 2, "promoted past the last stage"
    assert [p["track"] for p in cb.promotions] == ["straight-5", "straight-10"]


def _promoted_within(success: float, episodes: int, trials: int, seed: int) -> list[int | None]:
    """Per trial, the episode count at which a policy of true ``success`` is promoted."""
    rng = np.random.default_rng(seed)
    out: list[int | None] = []
    for _ in range(trials):
        cb = CurriculumCallback(STAGES, window=50, threshold=0.8)
        results = rng.random(episodes) < success
        at = None
        for start in range(0, episodes, 10):  # batches, as finished drones report them
            cb.record_episodes(results[start:start + 10])
            if cb.pending:
                at = start + 10
                break
        out.append(at)
    return out


def test_promotion_is_a_sound_test_statistically() -> None:
    """A true 0.70 is promoted within 2,000 episodes in at most 5 % of runs (the sliding
    window of old did so in all); a true 0.90 within a bounded number of episodes."""
    weak = _promoted_within(0.70, 2000, trials=300, seed=1)
    assert sum(at is not None for at in weak) / len(weak) <= 0.05
    strong = _promoted_within(0.90, 2000, trials=300, seed=2)
    assert all(at is not None and at <= 500 for at in strong)
    assert np.median([at for at in strong]) <= 200


def test_state_round_trip() -> None:
    model = _model()
    cb = _callback(model)
    cb.record_episodes([True] * 150)
    cb.on_rollout_end()
    cb.record_episodes([True] * 50 + [False, True, True])
    fresh = _callback(model)
    fresh.load_state_dict(cb.state_dict())
    assert fresh.state_dict() == cb.state_dict()
    assert fresh.track == "straight-5" and list(fresh.recent) == [False, True, True]


class _PromoteAfterSecondRollout(BaseCallback):
    def __init__(self, curriculum: CurriculumCallback):
        super().__init__()
        self.curriculum = curriculum
        self.rollouts = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.rollouts += 1
        if self.rollouts == 2:
            self.curriculum.record_episodes([True] * 150)


class _RecordOptimizerLR(BaseCallback):
    """The optimizer's rate as the previous update left it (read before each rollout)."""

    def __init__(self):
        super().__init__()
        self.rates: list[float] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        if self.model._n_updates:
            self.rates.append(self.model.policy.optimizer.param_groups[0]["lr"])

    def _on_training_end(self) -> None:
        self.rates.append(self.model.policy.optimizer.param_groups[0]["lr"])


def test_promotion_lowers_the_optimizer_rate_for_good() -> None:
    lr = 1e-3
    model = _model(lr)
    curriculum = CurriculumCallback(STAGES, window=50, threshold=0.8, lr_decay=0.7)
    recorder = _RecordOptimizerLR()
    callbacks = CallbackList([_PromoteAfterSecondRollout(curriculum), curriculum, recorder])
    model.learn(total_timesteps=5 * 4 * 16, callback=callbacks)
    # Update 1 ran at the full rate; the promotion came at the end of rollout 2, before
    # update 2; every later update, where SB3 recomputes the rate from lr_schedule,
    # keeps the lower one.
    assert recorder.rates[0] == pytest.approx(lr)
    assert len(recorder.rates) == 5
    assert recorder.rates[1:] == pytest.approx([0.7 * lr] * 4)
    assert curriculum.track == "straight-5"


def test_config_errors_name_file_key_and_range(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nn_epochs = 0\n")
    with pytest.raises(IcarusUserError, match=r"bad.toml \[train\].*n_epochs.*greater than"):
        load_run_config(bad)
    bad.write_text("[curriculum]\nthreshhold = 0.9\n")
    with pytest.raises(IcarusUserError, match=r"threshhold: unknown key"):
        load_run_config(bad)
    bad.write_text("[trian]\nsteps = 1\n")
    with pytest.raises(IcarusUserError, match=r"unknown table"):
        load_run_config(bad)


def test_precedence_defaults_file_flags(tmp_path) -> None:
    f = tmp_path / "c.toml"
    f.write_text("[train]\nsteps = 1234\nseed = 5\n[env]\nrandom_start_gate = true\n")
    config = load_run_config(f, seed=9, steps=None)
    assert config.train.steps == 1234 and config.train.seed == 9
    assert config.env.random_start_gate and config.train.n_epochs == TrainConfig().n_epochs
    assert load_run_config(config_file=None).train == TrainConfig()
    round_trip = tmp_path / "r.toml"
    round_trip.write_text(config.to_toml())
    assert load_run_config(round_trip) == config


def test_stage_tracks_from_family() -> None:
    assert CurriculumConfig().stage_tracks("circle-8") == ["circle-3", "circle-5", "circle-10"]
    with pytest.raises(IcarusUserError, match="family"):
        CurriculumConfig().stage_tracks("hover")
