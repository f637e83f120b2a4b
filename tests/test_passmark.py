"""The pass-mark helper of the pilot-flying tests (tests/passmark.py)."""

from math import comb

import pytest
from passmark import pass_mark


def _p_below(k, n, p):
    return sum(comb(n, i) * p ** i * (1 - p) ** (n - i) for i in range(k))


@pytest.mark.parametrize(("rate", "n"), [(1.0, 8), (0.97, 100), (0.77, 8), (0.6, 8), (0.5, 20)])
def test_the_mark_is_the_highest_a_pilot_at_its_rate_misses_rarely(rate, n):
    k = pass_mark(rate, n)
    assert _p_below(k, n, rate) < 1e-3  # a pilot at its recorded rate fails rarely
    assert k == n or _p_below(k + 1, n, rate) >= 1e-3  # and the mark is as high as that allows


def test_a_pilot_recorded_at_100_percent_must_succeed_every_time():
    assert pass_mark(1.0, 8) == 8 and pass_mark(0.0, 8) == 0
    with pytest.raises(ValueError, match="fraction"):
        pass_mark(97.0, 8)
