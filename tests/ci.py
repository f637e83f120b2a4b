"""Skips that hide a missing component fail under CI.

`.ci/run` exports ``ICARUS_CI=1``. There, a test that would skip because a component the
CI is meant to provide is absent (the PostgreSQL server of the sweep test, the crazyflow
plugin) fails with the same reason instead; on a developer's machine it still skips.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest


def in_ci() -> bool:
    return os.environ.get("ICARUS_CI") == "1"


def missing(reason: str) -> None:
    """Skip the test for ``reason``, or fail it under CI (ICARUS_CI=1)."""
    if in_ci():
        pytest.fail(f"ICARUS_CI=1 and {reason}", pytrace=False)
    pytest.skip(reason, allow_module_level=True)


def require_module(name: str, reason: str | None = None) -> ModuleType:
    """``pytest.importorskip`` that fails under CI instead of skipping."""
    try:
        return importlib.import_module(name)
    except ImportError:
        missing(reason or f"{name} is not installed")
        raise  # not reached: missing() raises
