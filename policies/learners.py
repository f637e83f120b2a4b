"""The two PPO learners behind ``icarus train`` and how to tell their saved models apart.

``[train] learner`` picks one: ``"sbx"`` (``policies.sbx``: SBX's JAX PPO with this
package's fused rollout and update) or ``"sb3"`` (``policies.sb3``: stable-baselines3's
torch PPO, the learner every shipped pilot was trained with). Both are SB3 algorithm
classes: the same callbacks, logger, VecNormalize, checkpoints and ``--resume``. A saved
model says which learner wrote it (SB3's zip holds ``policy.pth``; SBX's keeps its
parameters in the pickled policy instead), so resuming, exporting and flying a model
never depend on what today's config says.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from icarus.errors import IcarusUserError

LEARNERS = ("sbx", "sb3")


def learner_of(model_zip: Path) -> str:
    """``"sb3"`` or ``"sbx"``: the learner that wrote the model file ``model_zip``."""
    try:
        with zipfile.ZipFile(model_zip) as z:
            names = set(z.namelist())
            data = z.read("data").decode("utf-8", "replace") if "data" in names else ""
    except (OSError, zipfile.BadZipFile) as exc:
        raise IcarusUserError(f"{model_zip}: not a readable model file ({exc}); give a "
                              "model.zip written by `icarus train`") from None
    if "policy.pth" in names:
        return "sb3"
    if "policies.sbx" in data:
        return "sbx"
    raise IcarusUserError(f"{model_zip}: a zip that neither learner wrote (no policy.pth, no "
                          "sbx policy); give a model.zip written by `icarus train`")


def model_class(learner: str) -> Any:
    if learner == "sbx":
        from .sbx.ppo import SbxPPO

        return SbxPPO
    if learner == "sb3":
        from stable_baselines3 import PPO

        return PPO
    raise IcarusUserError(f"learner {learner!r} is not one of {', '.join(LEARNERS)}")


def build_model(venv: Any, train: Any, actor_dim: int | None = None) -> Any:
    """A new PPO model of ``train.learner`` for ``venv``."""
    if train.learner == "sbx":
        from .sbx.ppo import build_sbx_ppo

        return build_sbx_ppo(venv, train, actor_dim=actor_dim)
    from .sb3.ppo import build_ppo

    return build_ppo(venv, train, actor_dim=actor_dim)


def load_model(model_zip: Path, env: Any = None, custom_objects: dict | None = None) -> Any:
    """The saved model ``model_zip`` with the learner that wrote it."""
    cls = model_class(learner_of(model_zip))
    return cls.load(str(model_zip), env=env, device="cpu", custom_objects=custom_objects)


def actor_layers(model: Any) -> tuple[list[tuple[np.ndarray, np.ndarray]], str, bool]:
    """The actor of a PPO model of either learner as ((weight (out, in), bias) per layer,
    hidden activation, tanh mean): what the weights-only pilot file holds."""
    policy = model.policy
    if hasattr(policy, "nets"):  # the sbx learner's policy
        nets = policy.nets
        return nets.actor_linears(policy.params), nets.activation, nets.tanh_mean
    import torch

    from .sb3.ppo import TanhMeanMixin

    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    linears.append(policy.action_net)
    activation = "tanh" if any(
        isinstance(m, torch.nn.Tanh) for m in policy.mlp_extractor.policy_net) else "relu"
    layers = [(m.weight.detach().numpy().astype(np.float32),
               m.bias.detach().numpy().astype(np.float32)) for m in linears]
    return layers, activation, isinstance(policy, TanhMeanMixin)
