"""Pass marks of the pilot-flying tests, derived from each pilot's recorded rate."""

from __future__ import annotations

from math import comb


def pass_mark(recorded_rate: float, episodes: int, risk: float = 1e-3) -> int:
    """The fewest successes out of ``episodes`` that a test may demand of a pilot recorded
    at ``recorded_rate`` (a fraction, from its committed JSON or its file's metadata).

    It is the largest ``k`` with ``P(X < k) < risk`` for ``X ~ Binomial(episodes,
    recorded_rate)``: a pilot that still flies at its recorded rate fails a test of ``X >=
    k`` with probability below ``risk`` (default 1e-3), and a pilot that got worse fails it
    the more likely the worse it got. A pilot recorded at 100 % must succeed every time."""
    if not 0.0 <= recorded_rate <= 1.0:
        raise ValueError(f"recorded_rate is a fraction in [0, 1], got {recorded_rate}")
    below = 0.0  # P(X < k)
    for k in range(episodes + 1):
        term = comb(episodes, k) * recorded_rate ** k * (1 - recorded_rate) ** (episodes - k)
        if below + term >= risk:
            return k
        below += term
    return episodes
