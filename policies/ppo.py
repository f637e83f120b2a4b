"""The PPO builder and its learning-rate schedule (a factor the curriculum can lower)."""

from __future__ import annotations

from typing import Any


class ScaledSchedule:
    """A learning-rate schedule times a factor the curriculum lowers at each promotion.

    SB3 recomputes the optimizer's rate from ``model.lr_schedule`` at every
    update, so this is where a decay must live. Picklable (no lambdas).
    """

    def __init__(self, initial: float, kind: str = "constant", factor: float = 1.0):
        self.initial = float(initial)
        self.kind = kind
        self.factor = float(factor)

    def __call__(self, progress_remaining: float) -> float:
        base = self.initial * (progress_remaining if self.kind == "linear" else 1.0)
        return base * self.factor

    def __repr__(self) -> str:
        return f"ScaledSchedule({self.initial}, {self.kind!r}, factor={self.factor})"


def install_schedule(model: Any, initial: float, kind: str, factor: float) -> ScaledSchedule:
    """Make ``model`` use ``ScaledSchedule`` (also after ``PPO.load``, which rebuilds it)."""
    schedule = ScaledSchedule(initial, kind, factor)
    model.learning_rate = schedule
    model.lr_schedule = schedule
    return schedule


def build_ppo(venv: Any, train: Any, tensorboard_log: str | None = None) -> Any:
    """PPO with an MLP policy ([256, 256] tanh by default) on CPU, from a ``TrainConfig``."""
    import torch
    from stable_baselines3 import PPO

    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[train.activation]
    schedule = ScaledSchedule(train.learning_rate, train.lr_schedule)
    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=schedule,
        n_steps=train.n_steps,
        batch_size=train.batch_size,
        n_epochs=train.n_epochs,
        gamma=train.gamma,
        gae_lambda=train.gae_lambda,
        clip_range=train.clip_range,
        ent_coef=train.ent_coef,
        vf_coef=train.vf_coef,
        max_grad_norm=train.max_grad_norm,
        target_kl=train.target_kl,
        policy_kwargs={
            "net_arch": {"pi": list(train.net_arch), "vf": list(train.net_arch)},
            "activation_fn": activation,
            "log_std_init": train.log_std_init,
        },
        tensorboard_log=tensorboard_log,
        seed=train.seed,
        device="cpu",
        verbose=0,
    )
