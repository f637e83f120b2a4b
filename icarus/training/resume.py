"""Starting and resuming a run: the output directory and the merged config."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..config import RunConfig
from ..errors import IcarusUserError, format_validation_error


def prepare_out_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise IcarusUserError(f"--out {out} is a file; give a directory for the run")
    if (out / "config.toml").exists() or (out / "checkpoints").exists():
        raise IcarusUserError(
            f"{out} already holds a training run; continue it with --resume {out}, or "
            "choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)


def load_resume_config(run_dir: Path, config_file: Path | None,
                       env_flags: dict[str, Any] | None = None, **flags: Any) -> RunConfig:
    """The run's saved config, then ``config_file`` and ``flags`` on top (e.g. more steps)."""
    from ..config import load_run_config, read_config_tables
    from ..files import read_toml

    saved = run_dir / "config.toml"
    if not saved.is_file():
        raise IcarusUserError(
            f"--resume {run_dir}: no config.toml there; point --resume at a run directory "
            "written by `icarus train --out`"
        )
    base = read_toml(saved, "run config")
    if config_file is not None:
        extra = read_config_tables(config_file)
        _refuse_network_changes(base, extra, run_dir, config_file)
        _deep_update(base, extra)
    try:
        text = RunConfig.model_validate(base).to_toml()
    except ValidationError as exc:
        source = f"{saved}" + (f" with {config_file}" if config_file else "")
        raise IcarusUserError(format_validation_error(exc, source)) from None
    merged = run_dir / ".resume-config.toml"
    merged.write_text(text)
    try:
        return load_run_config(merged, env_flags, **flags)
    finally:
        merged.unlink(missing_ok=True)


# Settings that shape the network or what it reads: a checkpoint holds that network, so a
# resumed run cannot take new values (a new run can). (table, key): what it is.
FIXED_ON_RESUME = {
    ("train", "method"): "the training method",
    ("train", "net_arch"): "the network's layer sizes",
    ("train", "activation"): "the network's activation",
    ("train", "critic"): "the critic's inputs",
    ("train", "action_mean"): "the policy's mean head (linear or tanh)",
    ("train", "precision"): "the policy class the checkpoint was saved with",
    ("train", "log_std_init"): "the starting exploration std of a new network",
    ("train", "normalize_obs"): "the observation normalization the network was trained behind",
    ("train", "normalize_reward"): "the return normalization its statistics were kept for",
    ("env", "observation"): "the observation layout the network reads",
    ("distill", "history"): "the observations a student's network reads",
    ("distill", "history_stride"): "the spacing of a student's observation history",
    ("distill", "recurrent"): "a student's recurrent cell",
}


def _refuse_network_changes(saved: dict[str, Any], extra: dict[str, Any], run_dir: Path,
                            config_file: Path) -> None:
    """Refuse an overlay ``extra`` that changes a ``FIXED_ON_RESUME`` setting of the run's
    saved config (unset keys of the saved file are the defaults)."""
    defaults = RunConfig()
    for (table, name), what in FIXED_ON_RESUME.items():
        if name not in extra.get(table, {}):
            continue
        before = saved.get(table, {}).get(name, getattr(getattr(defaults, table), name))
        after = extra[table][name]
        if isinstance(before, (list, tuple)) and isinstance(after, (list, tuple)):
            before, after = list(before), list(after)
        if before != after:
            raise IcarusUserError(
                f"{config_file}: [{table}] {name} = {after!r}, but the run in {run_dir} was "
                f"trained with {name} = {before!r} ({what}), which its checkpoint keeps; "
                f"drop {name} from the config to resume, or start a new run with --out"
            )


def _deep_update(base: dict[str, Any], extra: dict[str, Any]) -> None:
    """Merge ``extra`` into ``base`` table by table (``[env.reward]`` keeps unset keys)."""
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
