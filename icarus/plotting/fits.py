"""The sysid picture: measured against fitted specific force and gyro."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:

    pass



def plot_sysid(rec, result, guess, path: Path) -> None:
    """Measured against fitted: the accelerometer and the gyro over the flight."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec, gyro = result.prediction(rec, guess)
    t = np.arange(rec.steps) / rec.control_hz
    fig, axes = plt.subplots(6, 1, figsize=(11, 11), sharex=True)
    for i, axis in enumerate("xyz"):
        for row, (measured, fitted, unit, what) in enumerate((
                (rec.specific_force[1:, i], spec[:, i], "m/s^2", "specific force"),
                (rec.gyro[1:, i], gyro[:, i], "rad/s", "gyro"))):
            ax = axes[2 * i + row]
            ax.plot(t, measured, lw=0.8, label="measured")
            ax.plot(t, fitted, lw=0.8, ls="--", label="fitted model")
            ax.set_ylabel(f"{what} {axis} ({unit})", fontsize=8)
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"icarus sysid: {result.drone.name}, residual rms "
                 + ", ".join(f"{k} {v:.2g}" for k, v in result.residual_rms.items()),
                 fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)

