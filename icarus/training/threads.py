"""How many CPU threads and devices a training's learner uses (``[train] torch_threads`` for
the sb3 learner; for sbx, ``[train] jax_threads`` and ``overlap_update``).

XLA reads its settings once, when JAX first starts its CPU backend; a process whose JAX is
already running keeps what it started with (a warning says so when that differs). The
sbx learner's overlapped update runs on a second host device (XLA's
``--xla_force_host_platform_device_count=2``) with one thread per XLA program, so the
update takes one core while the env and the acting network take the other.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

ONE_THREAD = "--xla_cpu_multi_thread_eigen=false"
TWO_DEVICES = "--xla_force_host_platform_device_count=2"


def jax_started() -> bool:
    """Whether JAX's backend already runs in this process (its flags are then fixed)."""
    if sys.modules.get("jax") is None:
        return False
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge._backends)
    except (ImportError, AttributeError):
        return True


def wanted_flags(train: Any) -> list[str]:
    """The XLA flags the sbx learner of ``train`` runs with."""
    flags = []
    if getattr(train, "overlap_update", False):
        flags += [TWO_DEVICES, ONE_THREAD]
    elif int(getattr(train, "jax_threads", 0)) == 1:
        flags.append(ONE_THREAD)
    return flags


def apply_thread_policy(train: Any, learner: str) -> None:
    """Set the threads (and, for sbx, the XLA devices) the ``learner`` of ``train`` uses."""
    if learner == "sb3":
        if train.torch_threads:
            import torch

            torch.set_num_threads(train.torch_threads)
        return
    current = os.environ.get("XLA_FLAGS", "")
    missing = [flag for flag in wanted_flags(train) if flag not in current.split()]
    if not missing:
        return
    if jax_started():
        warnings.warn(f"the sbx learner wants the XLA flags {' '.join(missing)} ([train] "
                      "overlap_update / jax_threads), but JAX already runs in this process "
                      "without them; it trains without (start a new process to have them)",
                      stacklevel=2)
        return
    os.environ["XLA_FLAGS"] = " ".join([current, *missing]).strip()
