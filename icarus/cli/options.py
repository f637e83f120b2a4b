"""Options shared by several commands (one spelling, one help text each) and their parsing."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError

from ..errors import IcarusUserError

DRONE_HELP = "Drone: a preset (see `icarus drones`) or a drone TOML file."

# one alias per option that several commands share (typer reads the Annotated metadata)
AsJson = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]
JsonReport = Annotated[Path | None, typer.Option("--json", help="Write the report here.")]
JsonFigures = Annotated[Path | None, typer.Option("--json", help="Write the figures here.")]


def env_config_from(config_file: Path | None, base: dict[str, Any] | None = None, **flags: Any):
    """EnvConfig from defaults < ``base`` (a run's [env]) < the file's [env] < given flags."""
    from ..config import read_config_tables
    from ..env import EnvConfig
    from ..errors import format_validation_error

    data: dict[str, Any] = dict(base or {})
    if config_file is not None:
        data.update(read_config_tables(config_file).get("env", {}))
    data.update({k: v for k, v in flags.items() if v is not None})
    if isinstance(flags.get("drone"), str):  # --drone FILE: its own errors, without a prefix
        from ..drone import PRESETS, resolve_drone

        if flags["drone"] not in PRESETS:
            data["drone"] = resolve_drone(flags["drone"])
    try:
        return EnvConfig.model_validate(data)
    except ValidationError as exc:
        source = f"{config_file} [env]" if config_file else "options"
        raise IcarusUserError(format_validation_error(exc, source)) from None


BACKEND_OPTION_HELP = ("A backend option KEY=VALUE (repeatable; the value is read as JSON "
                       "if it parses, else as text), e.g. address=udp:127.0.0.1:14550.")


def parse_backend_options(pairs: list[str] | None) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> a dict (values as JSON where they parse: true, 16, -1)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise IcarusUserError(f"--backend-option {pair!r}: write KEY=VALUE, for example "
                                  "address=udp:127.0.0.1:14550")
        try:
            out[key.strip()] = json.loads(value)
        except ValueError:
            out[key.strip()] = value
    return out


# --- commands ---------------------------------------------------------------------------

