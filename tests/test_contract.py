"""The backend contract, run on every registered backend.

A new backend gets this whole suite by registering under the
``icarus.backends`` entry-point group; the checks are the ones
`icarus check-backend` runs.
"""

import pytest

from icarus.conformance import REQUIRED_CHECKS, run_check
from icarus.registry import backend_names


@pytest.mark.parametrize("check", REQUIRED_CHECKS)
@pytest.mark.parametrize("backend", backend_names())
def test_backend_conforms(backend: str, check: str) -> None:
    result = run_check(backend, check)
    assert result.passed, f"{backend}/{check}: {result.figure} {result.detail}"
