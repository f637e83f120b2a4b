"""Errors that mean "the user asked for something wrong", and the helpers that word them.

The CLI turns an ``IcarusUserError`` into one line on stderr and exit status 2,
never a traceback. Everything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pydantic import ValidationError


class IcarusUserError(ValueError):
    """Bad input: the message names the value, the cause and the fix."""


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """'; valid choices: a, b (did you mean 'a'?)' for an error message."""
    choices = sorted(choices)
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.5)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return f"; valid choices: {', '.join(choices)}{hint}"


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line for all problems: the source (file), each field path, its value, the fix."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key; remove it or check its spelling"
        elif err["type"] == "missing":
            msg = "required key is missing; add it"
        else:
            value = err.get("input")
            if not isinstance(value, dict) and "got" not in msg:
                shown = repr(value)
                msg += f" (got {shown if len(shown) <= 60 else shown[:57] + '...'})"
        parts.append(f"{loc}: {msg}")
    return f"{source}: invalid: " + "; ".join(parts)
