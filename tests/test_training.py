"""`icarus train` end to end on a tiny budget: run directory, TensorBoard tags, resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from tiny import tiny_config
from typer.testing import CliRunner

from icarus.cli import app
from icarus.config import load_run_config
from icarus.errors import IcarusUserError
from icarus.reward import COMPONENTS

TINY = tiny_config({"enabled": True, "stages": [3, 5]}, keep_checkpoints=2, eval_episodes=4)

REQUIRED_TAGS = {
    *(f"reward/{name}" for name in COMPONENTS),
    "race/success_rate",
    "race/crash_rate",
    "race/gates_passed_mean",
    "race/avg_speed_at_gates",
    "curriculum/stage",
    "train/learning_rate",
}


def _tags(tb_dir: Path) -> set[str]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags: set[str] = set()
    for events in tb_dir.glob("events.out.tfevents.*"):
        acc = EventAccumulator(str(events))
        acc.Reload()
        tags |= set(acc.Tags()["scalars"])
    return tags


def _invoke(*args: str) -> None:
    result = CliRunner().invoke(app, list(args), catch_exceptions=False)
    assert result.exit_code == 0, result.output


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("train")
    config = root / "tiny.toml"
    config.write_text(TINY)
    out = root / "run"
    _invoke("train", "--steps", "3000", "--out", str(out), "--config", str(config),
            "--seed", "3", "--quiet")
    return out


def test_short_run_writes_the_run_directory(short_run: Path) -> None:
    checkpoints = sorted((short_run / "checkpoints").iterdir())
    assert checkpoints, "no checkpoint written"
    assert len(checkpoints) <= 2, "keep_checkpoints not applied"
    for folder in [*checkpoints, short_run / "final"]:
        assert (folder / "model.zip").is_file()
        assert (folder / "vecnormalize.pkl").is_file()
        assert json.loads((folder / "state.json").read_text())["num_timesteps"] > 0
    assert not list((short_run / "checkpoints").glob(".tmp-*")), "temporary folder left behind"
    assert (short_run / "pilot.npz").stat().st_size < 5_000_000
    config = load_run_config(short_run / "config.toml")
    assert config.train.seed == 3 and config.train.num_envs == 16
    report = json.loads((short_run / "eval.json").read_text())
    assert report["episodes"] == 4
    assert {"success_rate_pct", "gates_completed_pct", "crash_rate_pct"} <= set(report["metrics"])


def test_short_run_logs_every_tag(short_run: Path) -> None:
    missing = REQUIRED_TAGS - _tags(short_run / "tb")
    assert not missing, f"TensorBoard tags missing: {sorted(missing)}"


def test_resume_continues_step_count_and_curriculum(short_run: Path, tmp_path: Path) -> None:
    import shutil

    run = tmp_path / "run"
    shutil.copytree(short_run, run)
    before = json.loads((run / "final" / "state.json").read_text())
    _invoke("train", "--resume", str(run), "--steps", "5000", "--quiet")
    after = json.loads((run / "final" / "state.json").read_text())
    assert after["num_timesteps"] >= 5000 > before["num_timesteps"]
    cur_before, cur_after = before["curriculum"], after["curriculum"]
    assert cur_after["stage"] >= cur_before["stage"]
    assert cur_after["total_episodes"] > cur_before["total_episodes"]
    import csv

    rows = list(csv.DictReader((run / "tb" / "progress.csv").open()))
    steps = [int(r["time/total_timesteps"]) for r in rows if r.get("time/total_timesteps")]
    assert steps == sorted(steps), "step count restarted on resume"
    assert steps[0] < before["num_timesteps"], "the first session's rows were lost"
    assert steps[-1] == after["num_timesteps"]
    assert not (run / "tb" / "progress-previous.csv").exists()


def test_optimizer_and_normalization_survive_resume(short_run: Path) -> None:
    from icarus.policies.learners import learner_of, load_model

    model = load_model(short_run / "final" / "model.zip")
    if learner_of(short_run / "final" / "model.zip") == "sbx":
        adam = model.policy.opt_state[1]  # (the clip's empty state, Adam's) of the chain
        assert int(adam.count) > 0, "optimizer state not saved"
    else:
        state = model.policy.optimizer.state_dict()["state"]
        assert state and all(int(s["step"]) > 0 for s in state.values()), \
            "optimizer state not saved"
    import pickle

    with (short_run / "final" / "vecnormalize.pkl").open("rb") as f:
        vn = pickle.load(f)
    assert vn.obs_rms.count > 3000


def test_eval_loads_a_run_directory(short_run: Path, tmp_path: Path) -> None:
    report = tmp_path / "r.json"
    # the run directory flies its weights-only pilot.npz; the .zip is a pickle and needs
    # the explicit flag (tests/test_export.py checks the refusal)
    for policy, flags in ((short_run, []), (short_run / "final" / "model.zip",
                                            ["--allow-pickle"])):
        _invoke("eval", "--policy", str(policy), "--episodes", "3", "--json", str(report),
                "--quiet", *flags)
        assert json.loads(report.read_text())["episodes"] == 3


def test_resume_of_an_empty_dir_is_a_user_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["train", "--resume", str(tmp_path)])
    assert isinstance(result.exception, IcarusUserError)
    assert "config.toml" in str(result.exception)


def test_training_into_an_existing_run_is_refused(short_run: Path) -> None:
    result = CliRunner().invoke(app, ["train", "--out", str(short_run), "--steps", "10"])
    assert isinstance(result.exception, IcarusUserError)
    assert "--resume" in str(result.exception)


def test_hover_without_alive_reward_is_refused(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["train", "--track", "hover", "--steps", "10",
                                      "--out", str(tmp_path / "h")])
    assert isinstance(result.exception, IcarusUserError)
    assert "alive" in str(result.exception)


def test_pretrained_pilot_flies_straight_3() -> None:
    """The shipped pilot (the full 100-episode figure is in docs/results.md)."""
    from icarus import make_env
    from icarus.evaluation import evaluate, summarize
    from icarus.policies.loader import PRETRAINED, load_policy

    assert PRETRAINED.stat().st_size < 5_000_000
    results = evaluate(lambda n: make_env("mujoco", "straight-3", num_envs=n, seed=1),
                       lambda env: load_policy("pretrained", env), episodes=20, seed=1)
    assert summarize(results, {})["metrics"]["success_rate_pct"] >= 90.0


def test_vec_env_adapter_infos() -> None:
    from icarus import make_env
    from icarus.policies.sb3.vecenv import RaceVecEnv

    venv = RaceVecEnv(make_env("mujoco", "straight-3", num_envs=8, seed=0, episode_time=0.2))
    obs = venv.reset()
    assert obs.shape == (8, 39)
    done_seen = False
    for _ in range(12):
        obs, reward, dones, infos = venv.step(np.zeros((8, 4), dtype=np.float32))
        assert len(infos) == 8 and reward.shape == (8,)
        for i in np.flatnonzero(dones):
            done_seen = True
            info = infos[i]
            assert info["terminal_observation"].shape == (39,)
            assert info["TimeLimit.truncated"] in (True, False)
            assert set(info["episode"]) == {"r", "l", "t"}
            assert {"gates_passed", "success", "crash_cause", "lap_time", "speed"} <= set(info)
            total = sum(info["reward_components"].values())
            assert total == pytest.approx(info["episode"]["r"], rel=1e-4, abs=1e-4)
    assert done_seen
    venv.close()


@pytest.mark.parametrize("name", ["hover", "straight3", "circle8", "curriculum"])
def test_recipe_configs_validate(name: str, monkeypatch) -> None:
    from icarus.tracks import get_track

    root = Path(__file__).resolve().parents[1]
    monkeypatch.chdir(root)  # track paths in configs/ are relative to the repository root
    config = load_run_config(root / "configs" / f"{name}.toml")
    get_track(config.train.track)
    if name == "hover":
        assert config.env.reward.alive > 0
    if name == "circle8":
        assert config.env.random_start_gate and config.env.episode_time == 8.0
    if name == "curriculum":
        assert config.curriculum.enabled and config.curriculum.stages == [3, 5, 10]


def test_train_and_resume_on_a_track_file(tmp_path: Path) -> None:
    from icarus.tracks import get_track

    track = tmp_path / "my-track.toml"
    track.write_text(get_track("straight-3").model_copy(update={"name": "mine"}).to_toml())
    config = tmp_path / "tiny.toml"
    config.write_text(tiny_config({"enabled": False, "stages": [3, 5]}, keep_checkpoints=2,
                                  eval_episodes=4))
    out = tmp_path / "run"
    _invoke("train", "--steps", "600", "--out", str(out), "--config", str(config),
            "--track", str(track), "--quiet")
    assert json.loads((out / "eval.json").read_text())["track"] == str(track)
    _invoke("train", "--resume", str(out), "--steps", "1200", "--quiet")
    assert json.loads((out / "final" / "state.json").read_text())["track"] == str(track)


def test_resume_ignores_half_written_checkpoints(short_run: Path, tmp_path: Path) -> None:
    import shutil

    from icarus.config import load_run_config as load
    from icarus.training import Run

    run_dir = tmp_path / "run"
    shutil.copytree(short_run, run_dir)
    (run_dir / "checkpoints" / ".tmp-step_0000099999-123").mkdir()
    (run_dir / "checkpoints" / "step_0000099999").mkdir()  # no state.json: never finished
    run = Run(config=load(run_dir / "config.toml"), out=run_dir)
    names = [p.name for p in run.checkpoints()]
    assert names and "step_0000099999" not in names and names == sorted(names)


def test_resume_config_merges_nested_tables(short_run: Path, tmp_path: Path) -> None:
    """A resume --config that sets one reward weight keeps the run's other weights."""
    from icarus.training import load_resume_config

    run = tmp_path / "run"
    run.mkdir()
    text = (short_run / "config.toml").read_text()
    assert "gate_pass = 10.0" in text
    (run / "config.toml").write_text(text.replace("gate_pass = 10.0", "gate_pass = 3.0"))
    extra = tmp_path / "extra.toml"
    extra.write_text("[env.reward]\nprogress = 2.5\n")
    merged = load_resume_config(run, extra)
    assert merged.env.reward.progress == 2.5
    assert merged.env.reward.gate_pass == 3.0  # the run's own value, not the default
    assert merged.env.episode_time == 1.0
    extra.write_text("[trian]\nsteps = 5\n")
    with pytest.raises(IcarusUserError, match="unknown table"):
        load_resume_config(run, extra)


def test_a_resumed_run_trains_with_its_new_ppo_settings(short_run: Path, tmp_path: Path) -> None:
    """SB3's load() keeps the saved PPO settings; a resume --config that changes gamma,
    epochs or the entropy bonus must train with them (the run's config.toml says so)."""
    import shutil

    from icarus.policies.learners import load_model

    run = tmp_path / "run"
    shutil.copytree(short_run, run)
    extra = tmp_path / "extra.toml"
    extra.write_text("[train]\ngamma = 0.995\nn_epochs = 3\nent_coef = 0.01\n"
                     "clip_range = 0.1\n")
    _invoke("train", "--resume", str(run), "--config", str(extra), "--steps", "4000",
            "--quiet")
    model = load_model(run / "final" / "model.zip")
    assert (model.gamma, model.n_epochs, model.ent_coef) == (0.995, 3, 0.01)
    assert model.clip_range(1.0) == pytest.approx(0.1)
    assert load_run_config(run / "config.toml").train.gamma == 0.995
    import pickle

    with (run / "final" / "vecnormalize.pkl").open("rb") as f:
        assert pickle.load(f).gamma == 0.995  # the return statistics' discount follows


def test_a_resume_that_changes_the_network_is_refused(short_run: Path, tmp_path: Path) -> None:
    import shutil

    from icarus.training import load_resume_config

    run = tmp_path / "run"
    shutil.copytree(short_run, run)
    before = (run / "config.toml").read_text()
    extra = tmp_path / "extra.toml"
    extra.write_text("[train]\nnet_arch = [32, 32]\n")
    result = CliRunner().invoke(app, ["train", "--resume", str(run), "--config", str(extra),
                                      "--quiet"])
    assert isinstance(result.exception, IcarusUserError)
    message = str(result.exception)
    from icarus.config import TrainConfig

    own = str(TrainConfig().net_arch)  # the run trained with the default network
    assert "net_arch = [32, 32]" in message and own in message and "--out" in message
    assert (run / "config.toml").read_text() == before  # nothing of the run was touched
    extra.write_text('[env]\nobservation = "gate_frame"\n')  # same size, other meaning
    result = CliRunner().invoke(app, ["train", "--resume", str(run), "--config", str(extra),
                                      "--quiet"])
    assert isinstance(result.exception, IcarusUserError)
    assert "[env] observation = 'gate_frame'" in str(result.exception)
    extra.write_text(f"[train]\nnet_arch = {own}\n")  # the run's own value: no change
    assert list(load_resume_config(run, extra).train.net_arch) == TrainConfig().net_arch
