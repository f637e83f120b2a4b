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
        _deep_update(base, read_config_tables(config_file))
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


def _deep_update(base: dict[str, Any], extra: dict[str, Any]) -> None:
    """Merge ``extra`` into ``base`` table by table (``[env.reward]`` keeps unset keys)."""
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
