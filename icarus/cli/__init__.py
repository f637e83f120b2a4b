"""The ``icarus`` command line: one module per command family, each command parsing its
options, calling one library function and printing what it returns.

- ``catalog``: backends, tracks, drones, pilots
- ``evaluate``: eval
- ``training``: train, sweep, export, plot
- ``physics``: check-backend, sysid, bench, optimal
- ``bridge``: sim-server, fly

``app`` holds the typer app and ``main`` (the ``icarus`` entry point); ``options`` the
options several commands share; ``tables`` the printed report tables. A new command is a
function in the module of its family (docs/architecture.md, "Adding a command").
"""

from __future__ import annotations

from . import bridge, catalog, evaluate, physics, training  # noqa: F401  (registers commands)
from .app import app, main

__all__ = ["app", "main"]
