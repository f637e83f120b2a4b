"""A run's logged scalars as means per bin of steps: the curves docs/results.md quotes.

    python benchmarks/curve_bins.py RUN                        # rollout/success_rate per 2 M steps
    python benchmarks/curve_bins.py RUN --tag race/avg_speed_at_gates --tag train/std --bin 4e6

RUN is a run directory (its TensorBoard event files and its tb/progress*.csv, merged by
icarus.plotting.read_scalars). One row per bin [k * bin, (k + 1) * bin) that holds a
logged value: the bin's first step (millions) and each tag's mean over the bin.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def binned(steps: np.ndarray, values: np.ndarray, width: int) -> dict[int, float]:
    """Bin start -> mean of the finite values, for the bins that hold any."""
    keep = np.isfinite(values)
    bins, values = steps[keep] // width, values[keep]
    return {int(k) * width: float(values[bins == k].mean()) for k in np.unique(bins)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path, help="a run directory of `icarus train`")
    parser.add_argument("--tag", action="append", help="a logged scalar (repeatable; "
                        "default rollout/success_rate)")
    parser.add_argument("--bin", type=float, default=2e6, help="bin width in env steps")
    parser.add_argument("--from-step", type=float, default=0, help="first step shown")
    args = parser.parse_args()

    from icarus.errors import IcarusUserError
    from icarus.plotting import read_scalars

    tags = args.tag or ["rollout/success_rate"]
    width = int(args.bin)
    try:
        if width < 1:
            raise IcarusUserError(f"--bin {args.bin}: a bin must hold at least 1 step")
        scalars = read_scalars(args.run)
        missing = [t for t in tags if t not in scalars]
        if missing:
            raise IcarusUserError(f"{args.run}: no values of {missing}; logged tags include "
                                  f"{sorted(scalars)[:12]}")
    except IcarusUserError as exc:
        sys.exit(f"error: {exc}")
    columns = {t: binned(*scalars[t], width) for t in tags}
    starts = sorted(set().union(*columns.values()))
    print("step_from_M\t" + "\t".join(tags))
    for start in starts:
        if start + width <= args.from_step:
            continue
        cells = [f"{columns[t][start]:.3f}" if start in columns[t] else "" for t in tags]
        print(f"{start / 1e6:.1f}\t" + "\t".join(cells))


if __name__ == "__main__":
    main()
