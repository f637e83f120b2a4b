"""Helpers of the bridge tests: an in-process sim-server on loopback ports and the backend
options of a client that listens where it streams (not a test module)."""

from __future__ import annotations

import contextlib
import socket
import threading

from icarus.bridge.server import ServerConfig, SimServer


def free_port() -> int:
    """A UDP port free now on loopback (the client listens there; the server streams to it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_server(**settings):
    """A ``SimServer`` in a thread on port 0, streaming to a free client port; yields
    ``(server, options)``, ``options`` the client's backend options (address, listen)."""
    client = free_port()
    cfg = ServerConfig(port=0, client_port=client, duration=120.0, **settings)
    server = SimServer(cfg)
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    try:
        yield server, {"address": f"udp:127.0.0.1:{server.address[1]}",
                       "listen": f"udp:127.0.0.1:{client}"}
    finally:
        server.stop()
        thread.join(timeout=10)
