"""The JAX actor-critic of the ``sbx`` learner: flax MLPs, the diagonal Gaussian, the policy.

The networks are those of SB3's ``MlpPolicy`` (separate actor and critic MLPs, a
state-independent ``log_std``, orthogonal initialisation with gain sqrt(2) on the hidden
layers, 0.01 on the action head and 1 on the value head, zero biases), so a recipe means
the same network under either learner. ``tanh_mean`` puts ``tanh`` on the action head
(``[train] action_mean = "tanh"``); ``actor_dim`` makes the actor read only the first
``actor_dim`` values of each row (the privileged critic, ``[train] critic``).

The parameters are one pytree ``{"actor": ..., "critic": ...}`` under one Adam, as SB3
optimises its policy's parameters together (one loss, one gradient-norm clip).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from sbx.common.policies import BaseJaxPolicy

ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu}
_LOG_2PI = math.log(2.0 * math.pi)


class Mlp(nn.Module):
    """Hidden layers (orthogonal, gain sqrt(2)) and a linear head of ``out`` units."""

    hidden: Sequence[int]
    out: int
    head_gain: float
    activation: str = "tanh"
    inputs: int | None = None  # read only the first ``inputs`` values of a row

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        if self.inputs is not None:
            x = x[..., : self.inputs]
        act = ACTIVATIONS[self.activation]
        for size in self.hidden:
            x = act(nn.Dense(size, kernel_init=nn.initializers.orthogonal(math.sqrt(2.0)),
                             bias_init=nn.initializers.zeros)(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.head_gain),
                        bias_init=nn.initializers.zeros)(x)


def gaussian_log_prob(mean: jnp.ndarray, log_std: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
    """Log density of ``x`` under N(mean, exp(log_std)^2), summed over the action axis."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jnp.ndarray) -> jnp.ndarray:
    """Entropy of the diagonal Gaussian (state-independent std: one number)."""
    return jnp.sum(log_std + 0.5 * (1.0 + _LOG_2PI))


class ActorCritic:
    """The two networks and how to read them; pure functions of ``params``."""

    def __init__(self, action_dim: int, net_arch: dict[str, list[int]], activation: str,
                 log_std_init: float, tanh_mean: bool, actor_dim: int | None) -> None:
        self.action_dim = int(action_dim)
        self.net_arch = {"pi": list(net_arch["pi"]), "vf": list(net_arch["vf"])}
        self.activation = activation
        self.log_std_init = float(log_std_init)
        self.tanh_mean = bool(tanh_mean)
        self.actor_dim = None if actor_dim is None else int(actor_dim)
        self.actor = Mlp(self.net_arch["pi"], self.action_dim, 0.01, activation,
                         inputs=self.actor_dim)
        self.critic = Mlp(self.net_arch["vf"], 1, 1.0, activation)

    def init(self, key: jax.Array, obs_dim: int) -> dict[str, Any]:
        actor_key, critic_key = jax.random.split(key)
        dummy = jnp.zeros((1, obs_dim), jnp.float32)
        return {
            "actor": self.actor.init(actor_key, dummy),
            "critic": self.critic.init(critic_key, dummy),
            "log_std": jnp.full((self.action_dim,), self.log_std_init, jnp.float32),
        }

    def mean(self, params: dict[str, Any], obs: jnp.ndarray) -> jnp.ndarray:
        out = self.actor.apply(params["actor"], obs)
        return jnp.tanh(out) if self.tanh_mean else out

    def value(self, params: dict[str, Any], obs: jnp.ndarray) -> jnp.ndarray:
        return self.critic.apply(params["critic"], obs)[..., 0]

    def actor_linears(self, params: dict[str, Any]) -> list[tuple[np.ndarray, np.ndarray]]:
        """(weight (out, in), bias) of the actor's layers in order, as torch's Linear holds
        them (the weights-only pilot file's convention)."""
        layers = params["actor"]["params"]
        names = sorted(layers, key=lambda name: int(name.split("_")[-1]))
        return [(np.asarray(layers[n]["kernel"], np.float32).T.copy(),
                 np.asarray(layers[n]["bias"], np.float32).copy()) for n in names]


class JaxActorCriticPolicy(BaseJaxPolicy):
    """The SB3-facing policy object of the ``sbx`` learner (``model.policy``): holds the
    networks and their parameters; ``predict`` (deterministic: the mean) as SB3's does."""

    def __init__(self, observation_space, action_space, lr_schedule=None,
                 net_arch: dict[str, list[int]] | list[int] | None = None,
                 activation: str = "tanh", log_std_init: float = 0.0,
                 tanh_mean: bool = False, actor_dim: int | None = None) -> None:
        super().__init__(observation_space, action_space, squash_output=False)
        arch = net_arch if net_arch is not None else [256, 256]
        arch = arch if isinstance(arch, dict) else {"pi": list(arch), "vf": list(arch)}
        self.nets = ActorCritic(int(np.prod(action_space.shape)), arch, activation,
                                log_std_init, tanh_mean, actor_dim)
        self.params: dict[str, Any] | None = None
        self.opt_state: Any = None
        self._compile()

    def _compile(self) -> None:
        nets = self.nets
        self._mean = jax.jit(nets.mean)
        self._value = jax.jit(nets.value)

    def build(self, key: jax.Array) -> jax.Array:
        key, init_key = jax.random.split(key)
        self.params = self.nets.init(init_key, int(np.prod(self.observation_space.shape)))
        return key

    # pickling (SB3's save): the parameters as numpy arrays, the jitted functions rebuilt
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_mean", "_value"):
            state.pop(name, None)
        state["params"] = jax.tree_util.tree_map(np.asarray, self.params)
        state["opt_state"] = jax.tree_util.tree_map(np.asarray, self.opt_state)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._compile()

    def value(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self._value(self.params, jnp.asarray(obs, jnp.float32)))

    def _predict(self, observation, deterministic: bool = False):
        mean = self._mean(self.params, jnp.asarray(observation, jnp.float32))
        if deterministic:
            return mean
        self.key, noise = jax.random.split(getattr(self, "key", jax.random.PRNGKey(0)))
        std = jnp.exp(self.params["log_std"])
        return mean + std * jax.random.normal(noise, mean.shape)

    def forward(self, obs, deterministic: bool = False):
        return self._predict(obs, deterministic)
