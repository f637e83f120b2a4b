"""Two many-track evaluations of the same tracks, compared track by track.

    icarus eval --policy A --tracks generated --count 200 --seed 3000000 --json a.json
    icarus eval --policy B --tracks generated --count 200 --seed 3000000 --json b.json
    python benchmarks/compare_evals.py a.json b.json

Each report's ``per_track`` columns (written by `icarus eval --tracks generated`) pair up
by track: the tracks both finish, each alone, neither; the difference in success with its
exact two-sided sign-test p-value over the discordant tracks (McNemar's test). Two
pilots' success rates on the same 200 tracks differ by chance far less than on two
different sets of 200, since most tracks are finished (or failed) by both.
"""

from __future__ import annotations

import argparse
import json
import sys
from math import comb
from pathlib import Path


def sign_test_p(a_only: int, b_only: int) -> float:
    """Exact two-sided p-value of a_only against b_only discordant pairs at 1/2 each."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(a_only, b_only) + 1)) / 2**n
    return min(1.0, 2 * tail)


def paired(a: dict, b: dict) -> dict[str, float | int]:
    """The paired comparison of two reports' ``per_track`` columns (same tracks, in order)."""
    ra, rb = a["per_track"], b["per_track"]
    if ra["track"] != rb["track"]:
        raise ValueError("the two reports flew different tracks (compare evaluations with the "
                         "same --count and --seed)")
    both = sum(x and y for x, y in zip(ra["success"], rb["success"], strict=True))
    a_only = sum(x and not y for x, y in zip(ra["success"], rb["success"], strict=True))
    b_only = sum(y and not x for x, y in zip(ra["success"], rb["success"], strict=True))
    n = len(ra["track"])
    return {"tracks": n, "both": both, "a_only": a_only, "b_only": b_only,
            "neither": n - both - a_only - b_only,
            "success_a_pct": 100 * (both + a_only) / n, "success_b_pct": 100 * (both + b_only) / n,
            "difference_pts": 100 * (b_only - a_only) / n, "p": sign_test_p(a_only, b_only)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("a", type=Path, help="the first report (`icarus eval --json`)")
    parser.add_argument("b", type=Path, help="the second report, same tracks")
    args = parser.parse_args()
    try:
        reports = []
        for path in (args.a, args.b):
            report = json.loads(path.read_text())
            if "per_track" not in report:
                raise ValueError(f"{path} has no per_track columns: evaluate with "
                                 "`icarus eval --tracks generated ... --json FILE`")
            reports.append(report)
        r = paired(*reports)
    except (OSError, json.JSONDecodeError, ValueError) as exc:
        sys.exit(f"error: {exc}")
    print(f"{r['tracks']} tracks: both {r['both']}, {args.a.name} only {r['a_only']}, "
          f"{args.b.name} only {r['b_only']}, neither {r['neither']}")
    print(f"success {r['success_a_pct']:.1f} % -> {r['success_b_pct']:.1f} % "
          f"({r['difference_pts']:+.1f} points, sign test p = {r['p']:.3g})")


if __name__ == "__main__":
    main()
