"""The PPO builder, its learning-rate schedule (a factor the curriculum can lower) and the
bfloat16 trunk.

``precision = "bfloat16"`` runs the matrix products of the policy's and value function's
hidden layers (the MLP trunk, where nearly all of the update's arithmetic is) under CPU
autocast in bfloat16 during the PPO update; activations, the action and value heads, the
log-probabilities, the losses, Adam and the rollout's forward passes stay float32.
On a CPU with AMX or AVX512-BF16 a minibatch update of the default [256, 256] network
is about 2x faster (docs/results.md, "Training throughput"); elsewhere bfloat16 is
emulated and slower, so ``"auto"`` picks it only where oneDNN supports it natively.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    FlattenExtractor,
    MlpExtractor,
)


def bf16_supported() -> bool:
    """Whether this CPU runs bfloat16 matrix products natively (AMX / AVX512-BF16)."""
    import torch

    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bfloat16"`` where supported natively, else ``"float32"``."""
    if precision == "auto":
        return "bfloat16" if bf16_supported() else "float32"
    return precision


def _float_output(module, inputs, output):
    return output.float()


class Bf16MlpExtractor(MlpExtractor):
    """``MlpExtractor`` whose hidden layers' matrix products run in bfloat16 autocast. Each
    Linear's output is cast back to float32 (a forward hook, so the module tree and the
    parameter names stay those of the float32 extractor): the activations run in float32,
    where oneDNN's tanh is about 4x faster than in bfloat16, and the latents the heads see
    are float32."""

    def __init__(self, *args, **kwargs) -> None:
        import torch

        super().__init__(*args, **kwargs)
        for net in (self.policy_net, self.value_net):
            for layer in net:
                if isinstance(layer, torch.nn.Linear):
                    layer.register_forward_hook(_float_output)

    def forward(self, features):
        return self.forward_actor(features), self.forward_critic(features)

    # Only where gradients flow (the update's minibatches of thousands): the rollout's
    # batches of num_envs rows stay float32, where autocast's per-call weight casts would
    # cost more than the bfloat16 product saves.
    def forward_actor(self, features):
        import torch

        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=torch.is_grad_enabled()):
            return self.policy_net(features).float()

    def forward_critic(self, features):
        import torch

        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=torch.is_grad_enabled()):
            return self.value_net(features).float()


class Bf16ActorCriticPolicy(ActorCriticPolicy):
    """SB3's MLP actor-critic with the bfloat16 trunk (same parameters, same names, so
    checkpoints and exporters read it as the float32 policy)."""

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = Bf16MlpExtractor(self.features_dim, net_arch=self.net_arch,
                                              activation_fn=self.activation_fn,
                                              device=self.device)


class TanhMeanMixin:
    """A Gaussian policy whose mean is ``tanh`` of the action head (``[train] action_mean =
    "tanh"``): it stays inside the action bound, so the samples around it straddle the clip
    instead of all clipping alike. The std is SB3's state-independent ``log_std``."""

    def _get_action_dist_from_latent(self, latent_pi):
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise TypeError("action_mean = 'tanh' needs a diagonal Gaussian policy, got "
                            f"{type(self.action_dist).__name__}")
        mean = torch.tanh(self.action_net(latent_pi))
        return self.action_dist.proba_distribution(mean, self.log_std)


class TanhMeanPolicy(TanhMeanMixin, ActorCriticPolicy):
    """SB3's MLP actor-critic with a tanh mean."""


class TanhMeanBf16Policy(TanhMeanMixin, Bf16ActorCriticPolicy):
    """The bfloat16-trunk actor-critic with a tanh mean."""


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


# PPO settings a loaded model takes from this session's [train] table (SB3's load() keeps
# the saved ones otherwise); the learning rate goes through install_schedule.
RESUMABLE = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range",
             "ent_coef", "vf_coef", "max_grad_norm", "target_kl")


def resume_overrides(train: Any) -> dict[str, Any]:
    """``PPO.load`` custom objects: the ``RESUMABLE`` settings of ``train`` (a resumed run
    trains with the config it records, not with the first session's values)."""
    return {name: getattr(train, name) for name in RESUMABLE}


def install_schedule(model: Any, initial: float, kind: str, factor: float) -> ScaledSchedule:
    """Make ``model`` use ``ScaledSchedule`` (also after ``PPO.load``, which rebuilds it)."""
    schedule = ScaledSchedule(initial, kind, factor)
    model.learning_rate = schedule
    model.lr_schedule = schedule
    return schedule


class SliceExtractor(BaseFeaturesExtractor):
    """The first ``size`` values of each observation row (the actor's part of an
    observation that carries the critic's privileged block after it)."""

    def __init__(self, observation_space: Any, size: int) -> None:
        super().__init__(observation_space, features_dim=int(size))
        self.size = int(size)

    def forward(self, observations):
        return observations[:, :self.size]


class AsymmetricMlpExtractor(torch.nn.Module):
    """Actor and critic MLPs on inputs of different sizes (same attributes as SB3's
    ``MlpExtractor``, so the exporters read the actor as they always do)."""

    def __init__(self, pi_dim: int, vf_dim: int, net_arch: dict | list, activation_fn) -> None:
        super().__init__()
        arch = net_arch if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}

        def mlp(inputs: int, sizes: list[int]):
            layers, last = [], inputs
            for size in sizes:
                layers += [torch.nn.Linear(last, size), activation_fn()]
                last = size
            return torch.nn.Sequential(*layers), last

        self.policy_net, self.latent_dim_pi = mlp(pi_dim, list(arch["pi"]))
        self.value_net, self.latent_dim_vf = mlp(vf_dim, list(arch["vf"]))

    def forward(self, features):
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features):
        return self.policy_net(features)

    def forward_critic(self, features):
        return self.value_net(features)


class AsymmetricActorCriticPolicy(ActorCriticPolicy):
    """Asymmetric actor-critic: the actor sees the first ``actor_dim`` values of each
    observation (the pilot's observation), the critic all of it (that plus the privileged
    state and the randomization draws, ``RaceVecEnv(privileged=True)``)."""

    def __init__(self, observation_space, action_space, lr_schedule, actor_dim: int,
                 **kwargs) -> None:
        kwargs.update(features_extractor_class=SliceExtractor,
                      features_extractor_kwargs={"size": int(actor_dim)},
                      share_features_extractor=False)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def make_features_extractor(self):
        """The actor's slice first; the critic's (not shared) sees the whole row."""
        if "pi_features_extractor" in self._modules or "features_extractor" in self._modules:
            return FlattenExtractor(self.observation_space)
        return super().make_features_extractor()

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = AsymmetricMlpExtractor(
            self.pi_features_extractor.features_dim, self.vf_features_extractor.features_dim,
            self.net_arch, self.activation_fn)


class TanhMeanAsymmetricPolicy(TanhMeanMixin, AsymmetricActorCriticPolicy):
    """The asymmetric actor-critic with a tanh mean."""


def build_ppo(venv: Any, train: Any, tensorboard_log: str | None = None,
              actor_dim: int | None = None) -> Any:
    """PPO with an MLP policy ([256, 256] tanh by default) on CPU, from a ``TrainConfig``."""
    import torch
    from stable_baselines3 import PPO

    activation = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[train.activation]
    schedule = ScaledSchedule(train.learning_rate, train.lr_schedule)
    precision = resolve_precision(getattr(train, "precision", "float32"))
    tanh = getattr(train, "action_mean", "linear") == "tanh"
    if precision == "bfloat16":
        policy: Any = TanhMeanBf16Policy if tanh else Bf16ActorCriticPolicy
    else:
        policy = TanhMeanPolicy if tanh else "MlpPolicy"
    extra: dict[str, Any] = {}
    if actor_dim is not None:  # asymmetric: float32 (its extractor has no bfloat16 trunk)
        policy = TanhMeanAsymmetricPolicy if tanh else AsymmetricActorCriticPolicy
        extra = {"actor_dim": actor_dim}
    return PPO(
        policy,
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
            **extra,
        },
        tensorboard_log=tensorboard_log,
        seed=train.seed,
        device="cpu",
        verbose=0,
    )
