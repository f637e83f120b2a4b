"""Command latency: a per-drone queue at the physics rate.

A command written at physics step ``k`` reaches the controller at step
``k + d``, ``d = round(latency / physics_dt)`` (each channel of each drone
its own ``d``: body rates and thrust can lag differently). Until a drone has
``d`` commands in its queue the controller sees the reset command (hover
thrust, zero rates): the drone "was hovering" before its episode began.
"""

from __future__ import annotations

import numpy as np


def delay_steps(latency: np.ndarray, dt: float) -> np.ndarray:
    """(N,) whole physics steps nearest to ``latency`` (s), halves rounded up."""
    return np.floor(np.asarray(latency, dtype=np.float64).reshape(-1) / dt + 0.5 + 1e-9).astype(
        np.int64
    )


class CommandQueue:
    """Ring buffer of (N, 4) CTBR commands; column 0 (thrust) and 1:4 (rates) delayed apart."""

    def __init__(self, thrust_delay: np.ndarray, rate_delay: np.ndarray, idle: np.ndarray,
                 max_delay: int = 0):
        """``max_delay``: the longest delay (physics steps) ``set_delays`` may ask for later."""
        self.thrust_delay = np.asarray(thrust_delay, dtype=np.int64).copy()
        self.rate_delay = np.asarray(rate_delay, dtype=np.int64).copy()
        n = self.thrust_delay.size
        self.length = int(max(self.thrust_delay.max(), self.rate_delay.max(), max_delay)) + 1
        self.idle = np.asarray(idle, dtype=np.float64)  # (N, 4) the reset command
        self.buffer = np.broadcast_to(self.idle, (self.length, n, 4)).copy()
        self.head = 0
        self._rows = np.arange(n)
        self._out = np.empty((n, 4))
        self._check_uniform()

    def _check_uniform(self) -> None:
        # every drone with the same delays (no per-drone draws): plain slices, no gathers
        self._uniform = bool((self.thrust_delay == self.thrust_delay[0]).all()
                             and (self.rate_delay == self.rate_delay[0]).all())

    def set_delays(self, env_ids: np.ndarray, thrust_delay: np.ndarray,
                   rate_delay: np.ndarray) -> None:
        """New delays (physics steps) for drones ``env_ids`` (call ``reset`` for them too)."""
        longest = int(max(np.max(thrust_delay, initial=0), np.max(rate_delay, initial=0)))
        if longest >= self.length:
            raise ValueError(f"a delay of {longest} steps exceeds the queue's "
                             f"{self.length - 1}; size it with max_delay")
        self.thrust_delay[env_ids] = thrust_delay
        self.rate_delay[env_ids] = rate_delay
        self._check_uniform()

    @property
    def active(self) -> bool:
        return self.length > 1 and bool(self.thrust_delay.any() or self.rate_delay.any())

    def reset(self, env_ids: np.ndarray) -> None:
        self.buffer[:, env_ids] = self.idle[env_ids]

    def push_pop(self, command: np.ndarray) -> np.ndarray:
        """Write this step's command; return what each drone's controller sees now."""
        self.head = (self.head + 1) % self.length
        self.buffer[self.head] = command
        out = self._out
        if self._uniform:
            out[:, 0] = self.buffer[(self.head - self.thrust_delay[0]) % self.length, :, 0]
            out[:, 1:] = self.buffer[(self.head - self.rate_delay[0]) % self.length, :, 1:]
            return out
        out[:, 0] = self.buffer[(self.head - self.thrust_delay) % self.length, self._rows, 0]
        out[:, 1:] = self.buffer[(self.head - self.rate_delay) % self.length, self._rows, 1:]
        return out
