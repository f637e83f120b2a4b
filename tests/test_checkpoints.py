"""The run directory's one writer (PPO and DAgger): a kill at any moment of a checkpoint
swap leaves a complete copy that resume finds, the renames are flushed, the final save is
not cut by a signal."""

from __future__ import annotations

import json
import pickle
import signal
import zipfile
from pathlib import Path
from types import SimpleNamespace

import pytest
from tiny import tiny_config

from icarus.training import (
    Run,
    RunDirectory,
    checkpoint_problem,
    student_checkpoint_problem,
    train,
)
from icarus.training import checkpoints as ckpt


def _ppo_fill(steps: int):
    """The files of a PPO checkpoint (what ``checkpoint_problem`` checks), without a model."""
    def fill(tmp: Path) -> None:
        with zipfile.ZipFile(tmp / "model.zip", "w") as z:
            z.writestr("data", json.dumps({"steps": steps}))
            z.writestr("policy.pth", b"weights" * 100)
        (tmp / "vecnormalize.pkl").write_bytes(pickle.dumps(SimpleNamespace(obs_rms=steps)))
        (tmp / "state.json").write_text(json.dumps({"num_timesteps": steps}))
    return fill


def _directory(tmp_path: Path) -> RunDirectory:
    return RunDirectory(tmp_path / "run", checkpoint_problem)


def _steps(folder: Path) -> int:
    return json.loads((folder / "state.json").read_text())["num_timesteps"]


class Killed(Exception):
    """The process dying at this point."""


def _kill_at_rename(monkeypatch, n: int) -> None:
    """Make the ``n``-th ``Path.replace`` from now raise (a kill between the renames)."""
    real, calls = Path.replace, []

    def replace(self, target):
        calls.append(self)
        if len(calls) == n:
            raise Killed(f"killed before renaming {self.name}")
        return real(self, target)

    monkeypatch.setattr(Path, "replace", replace)


def _partials(directory: RunDirectory) -> list[str]:
    return sorted(p.name for parent in (directory.out, directory.checkpoints_dir)
                  if parent.is_dir() for p in parent.iterdir() if p.name.startswith("."))


def test_a_kill_between_the_renames_of_a_swap_leaves_the_new_copy_for_resume(
        tmp_path, monkeypatch, capsys):
    directory = _directory(tmp_path)
    directory.out.mkdir()
    directory.write(directory.final_dir, _ppo_fill(100))
    _kill_at_rename(monkeypatch, 2)  # final -> .old-final done, .tmp-final -> final not
    with pytest.raises(Killed):
        directory.write(directory.final_dir, _ppo_fill(200))
    monkeypatch.undo()
    assert not directory.final_dir.exists()  # the moment the old code lost both copies
    assert len(_partials(directory)) == 2
    folder, state = directory.resume_checkpoint()
    assert folder == directory.final_dir and state["num_timesteps"] == 200
    assert _partials(directory) == [] and checkpoint_problem(folder) is None
    assert "restored from .tmp-final-" in capsys.readouterr().err


def test_a_damaged_new_copy_falls_back_to_the_old_one(tmp_path, monkeypatch):
    """A power cut can lose the unflushed files of the new copy: the old one is promoted."""
    directory = _directory(tmp_path)
    directory.out.mkdir()
    directory.write(directory.final_dir, _ppo_fill(100))
    _kill_at_rename(monkeypatch, 2)
    with pytest.raises(Killed):
        directory.write(directory.final_dir, _ppo_fill(200))
    monkeypatch.undo()
    (tmp,) = directory.out.glob(".tmp-final-*")
    (tmp / "model.zip").write_bytes(b"PK\x03\x04 half")
    folder, state = directory.resume_checkpoint()
    assert folder == directory.final_dir and state["num_timesteps"] == 100
    assert _partials(directory) == []


def test_a_complete_copy_killed_before_its_rename_is_promoted_a_partial_one_removed(
        tmp_path, monkeypatch):
    directory = _directory(tmp_path)
    directory.save_checkpoint(1024, _ppo_fill(1024), keep=3)
    _kill_at_rename(monkeypatch, 1)  # a new checkpoint, killed at its only rename
    with pytest.raises(Killed):
        directory.save_checkpoint(2048, _ppo_fill(2048), keep=3)
    monkeypatch.undo()

    def half(tmp: Path) -> None:
        _ppo_fill(3072)(tmp)
        (tmp / "model.zip").write_bytes(b"PK\x03\x04 half")
        raise Killed("killed while writing")

    with pytest.raises(Killed):
        directory.save_checkpoint(3072, half, keep=3)
    assert [p.name for p in directory.checkpoints()] == ["step_0000001024"]
    folder, state = directory.resume_checkpoint()
    assert state["num_timesteps"] == 2048 and folder == directory.checkpoint_dir(2048)
    assert [p.name for p in directory.checkpoints()] == ["step_0000001024", "step_0000002048"]
    assert _partials(directory) == []


def test_a_kill_while_the_old_copy_is_deleted_keeps_the_new_one(tmp_path, monkeypatch):
    directory = _directory(tmp_path)
    directory.out.mkdir()
    directory.write(directory.final_dir, _ppo_fill(100))
    monkeypatch.setattr(ckpt.shutil, "rmtree", lambda *a, **k: None)  # old copy stays
    directory.write(directory.final_dir, _ppo_fill(200))
    monkeypatch.undo()
    assert len(_partials(directory)) == 1
    assert directory.resume_checkpoint()[1]["num_timesteps"] == 200
    assert _partials(directory) == []


def test_every_rename_is_followed_by_a_flush_of_its_folder(tmp_path, monkeypatch):
    directory = _directory(tmp_path)
    directory.out.mkdir()
    events: list[str] = []
    real_replace, real_sync = Path.replace, ckpt._fsync_dir

    def replace(self, target):
        events.append(f"rename {self.parent}")
        return real_replace(self, target)

    def sync(folder):
        events.append(f"fsync {folder}")
        real_sync(folder)

    monkeypatch.setattr(Path, "replace", replace)
    monkeypatch.setattr(ckpt, "_fsync_dir", sync)
    directory.write(directory.final_dir, _ppo_fill(100))
    directory.write(directory.final_dir, _ppo_fill(200))
    renames = [i for i, e in enumerate(events) if e.startswith("rename")]
    assert len(renames) == 3
    for i in renames:
        assert events[i + 1] == f"fsync {directory.out}", events


def test_the_dagger_checks_name_the_damaged_file(tmp_path):
    import numpy as np
    import torch

    folder = tmp_path / "step_0000001024"
    folder.mkdir()
    torch.save({"student": {}}, folder / "student.pt")
    np.savez_compressed(folder / "pilot.npz", meta=np.array("{}"), w0=np.zeros(3))
    (folder / "state.json").write_text(json.dumps(
        {"num_timesteps": 1024, "iteration": 1, "beta": 0.5, "stats": {}}))
    assert student_checkpoint_problem(folder) is None
    data = (folder / "student.pt").read_bytes()
    (folder / "student.pt").write_bytes(data[: len(data) // 2])
    assert "student.pt is truncated or corrupt" in student_checkpoint_problem(folder)
    (folder / "student.pt").unlink()
    assert student_checkpoint_problem(folder) == "student.pt is missing"


def test_the_final_save_runs_with_signals_held_off(tmp_path, monkeypatch):
    """A Ctrl-C during the final save would cut final/ and pilot.npz apart: it is ignored
    for that moment, as during the interrupt checkpoint."""
    from icarus.config import load_run_config

    config_file = tmp_path / "tiny.toml"
    config_file.write_text(tiny_config())
    seen = []
    real = Run.save_final

    def save_final(self):
        seen.append((signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)))
        return real(self)

    monkeypatch.setattr(Run, "save_final", save_final)
    # a known handler first: a process started in the background (nohup ... &) inherits
    # SIGINT already ignored, and restoring that would look like a leak
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        train(load_run_config(config_file, steps=512), tmp_path / "run", quiet=True)
        assert seen == [(signal.SIG_IGN, signal.SIG_IGN)]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    finally:
        signal.signal(signal.SIGINT, previous)
