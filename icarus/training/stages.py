"""A run's stages: the merged config of each training session that changed it.

``config.toml`` holds the config of the latest session (``--resume`` reads it and merges
its ``--config`` and flags on top). Each session whose merged config differs from the
previous stage's also adds ``stages/NN-config.toml`` (that config, read back by
``load_run_config``) and a row of ``stages/stages.json``: the stage's number, its file and
the step it started from. A multi-stage recipe (say a generalist trained in three stages,
each a resume with its own ``--config``) thus survives in the run directory, and a pilot
file's ``stages`` metadata lists the stages with the settings each changed
(``stage_summary``), so nobody types the recipe by hand.
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

from ..config import RunConfig

STAGES_DIR = "stages"
STAGES_INDEX = "stages.json"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    tmp.replace(path)


def stage_index(out: Path) -> list[dict[str, Any]]:
    """The rows of ``stages/stages.json`` (none for a run written before stages were kept)."""
    index = out / STAGES_DIR / STAGES_INDEX
    if not index.is_file():
        return []
    try:
        rows = json.loads(index.read_text())
    except (OSError, ValueError):
        return []
    return rows if isinstance(rows, list) else []


def record_stage(out: Path, config: RunConfig, from_step: int) -> Path:
    """Write this session's merged ``config`` as ``config.toml`` and, when it differs from
    the last stage's, as a new stage starting at ``from_step``; returns the stage's file.

    A run directory from before stages were kept has only its ``config.toml`` (the last of
    its earlier stages): that file becomes stage 1, its start step unknown (``None``)."""
    text = config.to_toml()
    folder = out / STAGES_DIR
    rows = stage_index(out)
    if not rows and (out / "config.toml").is_file() and from_step > 0:
        old = (out / "config.toml").read_text()
        folder.mkdir(parents=True, exist_ok=True)
        _write_atomic(folder / "01-config.toml", old)
        rows = [{"stage": 1, "config": "01-config.toml", "from_step": None}]
    if rows and (folder / rows[-1]["config"]).is_file() and \
            (folder / rows[-1]["config"]).read_text() == text:
        path = folder / rows[-1]["config"]
    else:
        folder.mkdir(parents=True, exist_ok=True)
        stage = len(rows) + 1
        path = folder / f"{stage:02d}-config.toml"
        _write_atomic(path, text)
        rows.append({"stage": stage, "config": path.name, "from_step": int(from_step)})
        _write_atomic(folder / STAGES_INDEX, json.dumps(rows, indent=2) + "\n")
    _write_atomic(out / "config.toml", text)
    return path


def _flat(config_text: str) -> dict[str, Any]:
    """``table.key`` -> value of a run config (the validated config when it still validates,
    so unset keys read as their defaults)."""
    data = tomllib.loads(config_text)
    try:
        data = RunConfig.model_validate(data).model_dump(mode="json")
    except ValueError:
        pass
    out: dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for key, inner in value.items():
                walk(f"{prefix}.{key}" if prefix else key, inner)
        else:
            out[prefix] = value

    walk("", data)
    return out


def stage_summary(out: Path) -> list[dict[str, Any]]:
    """Per stage: its number, the steps it started from and ran to (``None`` where unknown
    or still running), its config file (relative to the run) and ``changes``, the settings
    it changed (the first stage: against the defaults, i.e. its recipe)."""
    rows = stage_index(out)
    previous = _flat(RunConfig().to_toml())
    summary = []
    for i, row in enumerate(rows):
        path = out / STAGES_DIR / row["config"]
        try:
            current = _flat(path.read_text())
        except (OSError, ValueError):
            current = {}
        changes = {key: value for key, value in current.items()
                   if key not in previous or previous[key] != value}
        changes |= {key: None for key in previous if key not in current}
        later = rows[i + 1].get("from_step") if i + 1 < len(rows) else None
        summary.append({"stage": row["stage"], "from_step": row.get("from_step"),
                        "to_step": later, "config": f"{STAGES_DIR}/{row['config']}",
                        "changes": changes})
        previous = current
    return summary
