"""Pictures of a race: lap plots, an animated flight, and learning curves.

Everything renders with matplotlib's Agg backend (no display needed):

- ``plot_laps``: top-down and side views of a track with every evaluated
  flight path coloured by speed, crashes and missed gates marked, and the
  headline metrics of the report in the title (``icarus eval --plot``).
- ``plot_worst_tracks``: for an evaluation over many tracks, the tracks a pilot did worst
  on, each with its flight (``icarus eval --tracks generated --plot``).
- ``animate_episode``: the same two views of one episode as an animated GIF,
  written with pillow (``icarus eval --video``).
- ``plot_learning_curves``: a run's TensorBoard scalars as one PNG
  (``icarus plot RUN_DIR``).
- ``plot_optimal``: the time-optimal lap of ``icarus optimal --plot``;
- ``plot_sysid``: measured against fitted signals (``icarus sysid --plot``).

Modules: ``common`` (Agg, paths, colours), ``laps``, ``curves``, ``fits``.
"""

from .curves import find_event_files, plot_learning_curves, read_scalars
from .fits import plot_sysid
from .laps import animate_episode, headline, plot_laps, plot_optimal, plot_worst_tracks

__all__ = [
    "animate_episode", "find_event_files", "headline", "plot_laps", "plot_learning_curves",
    "plot_optimal", "plot_sysid", "plot_worst_tracks", "read_scalars",
]
