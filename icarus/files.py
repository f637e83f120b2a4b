"""Reading and writing the user's TOML files: one reader with one-line errors, one writer."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from .errors import IcarusUserError


def read_toml(path: Path, what: str, empty_hint: str = "") -> dict[str, Any]:
    """A TOML file as a dict; missing, broken or empty files are one-line user errors.

    ``what`` names the file's role in the message ("config", "track");
    ``empty_hint`` is appended to the message for an empty file.
    """
    if not path.is_file():
        raise IcarusUserError(f"{what} file {path} does not exist (or is not a file)")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise IcarusUserError(f"{path}: not valid TOML: {exc}") from None
    if not data:
        raise IcarusUserError(f"{path}: the file is empty{empty_hint}")
    return data


def load_toml_model(path: Path, model: type, what: str, empty_hint: str = ""):
    """A TOML file validated as the pydantic ``model`` (its ``name`` defaults to the file's
    stem); every problem in one line naming the file, the field, the value and the fix."""
    from pydantic import ValidationError

    from .errors import format_validation_error

    data = read_toml(path, what, empty_hint)
    data.setdefault("name", path.stem)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise IcarusUserError(format_validation_error(exc, str(path))) from None


def write_toml(data: dict[str, Any]) -> str:
    """``data`` as TOML text (tomli-w: strings escaped, tables nested).

    ``read_toml`` reads it back to ``data``."""
    import tomli_w

    # tomli-w puts every array element on a line of its own; arrays of plain scalars (vectors,
    # gains) read better on one line. Strings are escaped by tomli-w (no raw newlines), and an
    # element holding a bracket or brace is left as it is.
    return _ONE_LINE_ARRAY.sub(
        lambda m: "[" + ", ".join(x.strip().rstrip(",") for x in m.group(1).splitlines()) + "]",
        tomli_w.dumps(data),
    )


_ONE_LINE_ARRAY = re.compile(r"\[\n((?:    [^\n\[\]{}]*,\n)+)\]")
