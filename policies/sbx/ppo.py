"""``SbxPPO``: SBX's PPO with the rollout loop and the update of this package.

SBX (``sbx-rl``, SB3's algorithms in JAX by SB3's authors) keeps SB3's algorithm class --
``learn``, callbacks, the logger, ``save``/``load``, VecNormalize -- and runs the networks
in JAX. Measured here (docs/results.md, "A faster learner"), SBX's own PPO spends most of
an iteration outside XLA: one jitted call and two host syncs per minibatch, SB3's torch
rollout buffer, a jitted value call per timed-out env. This class keeps SBX's base and
replaces those two loops:

- the rollout: one jitted call per step (sample, log-probability, value, next key), the
  timed-out envs' terminal values in one padded call, the buffer as numpy arrays and
  GAE vectorized over envs (SB3's ``RolloutBuffer.compute_returns_and_advantage``);
- the update: every epoch and minibatch of a rollout in one XLA program (``lax.scan``),
  with SB3 PPO's losses, advantage normalization per minibatch, one Adam (eps 1e-5) over
  actor, critic and ``log_std`` with a global gradient-norm clip, and ``target_kl``'s
  early stop (the minibatch past 1.5 x target_kl is not applied, nor any after it).

The callbacks see the locals SB3's rollout gives them (``infos``, ``dones``, ``rewards``,
``new_obs``, ``actions``); the TensorBoard scalars are SB3 PPO's ``train/*`` names.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from sbx import PPO as _SbxPPO
from stable_baselines3.common.utils import FloatSchedule, explained_variance

from .networks import ActorCritic, JaxActorCriticPolicy, gaussian_entropy, gaussian_log_prob


def _optimizer(max_grad_norm) -> optax.GradientTransformation:
    # the learning rate is applied by hand (it changes every update; no re-trace)
    return optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.scale_by_adam(eps=1e-5))


def act(nets: ActorCritic, params, obs, key):
    """(next key, sampled actions, their log-probabilities, values) for a batch of rows."""
    key, noise = jax.random.split(key)
    mean = nets.mean(params, obs)
    log_std = params["log_std"]
    actions = mean + jnp.exp(log_std) * jax.random.normal(noise, mean.shape)
    return key, actions, gaussian_log_prob(mean, log_std, actions), nets.value(params, obs)


def ppo_update(nets: ActorCritic, params, opt_state, key, data, lr, clip_range, ent_coef,
               vf_coef, max_grad_norm, target_kl, *, n_epochs: int, batch_size: int,
               normalize_advantage: bool, early_stop: bool):
    """``n_epochs`` passes of shuffled minibatches over ``data`` (flat arrays, one row per
    sample). Returns the new parameters and optimizer state and per-minibatch metrics
    (``applied`` is 0 for the minibatches ``target_kl`` stopped)."""
    tx = _optimizer(max_grad_norm)
    n = data["obs"].shape[0]
    full = n // batch_size
    rest = n - full * batch_size

    def loss_fn(p, mb):
        mean = nets.mean(p, mb["obs"])
        log_std = p["log_std"]
        log_prob = gaussian_log_prob(mean, log_std, mb["actions"])
        adv = mb["advantages"]
        if normalize_advantage and adv.shape[0] > 1:
            adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
        log_ratio = log_prob - mb["log_probs"]
        ratio = jnp.exp(log_ratio)
        policy_loss = -jnp.minimum(adv * ratio,
                                   adv * jnp.clip(ratio, 1 - clip_range, 1 + clip_range)).mean()
        value_loss = jnp.mean((mb["returns"] - nets.value(p, mb["obs"])) ** 2)
        entropy_loss = -gaussian_entropy(log_std)
        loss = policy_loss + ent_coef * entropy_loss + vf_coef * value_loss
        approx_kl = jnp.mean((ratio - 1.0) - log_ratio)
        clip_fraction = jnp.mean((jnp.abs(ratio - 1.0) > clip_range).astype(jnp.float32))
        return loss, (policy_loss, value_loss, entropy_loss, approx_kl, clip_fraction)

    def step(carry, idx):
        p, o, stopped = carry
        mb = jax.tree_util.tree_map(lambda a: a[idx], data)
        (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(p, mb)
        approx_kl = aux[3]
        if early_stop:
            stopped = stopped | (approx_kl > 1.5 * target_kl)
        updates, new_o = tx.update(grads, o, p)
        new_p = optax.apply_updates(p, jax.tree_util.tree_map(lambda u: -lr * u, updates))
        keep = lambda new, old: jax.tree_util.tree_map(  # noqa: E731
            lambda a, b: jnp.where(stopped, b, a), new, old)
        applied = 1.0 - stopped.astype(jnp.float32)
        return (keep(new_p, p), keep(new_o, o), stopped), (loss, *aux, applied)

    def epoch(carry, epoch_key):
        perm = jax.random.permutation(epoch_key, n)
        carry, out = jax.lax.scan(step, carry, perm[: full * batch_size].reshape(full,
                                                                                batch_size))
        if rest:
            carry, last = step(carry, perm[full * batch_size:])
            out = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), out, last)
        return carry, out

    keys = jax.random.split(key, n_epochs)
    (params, opt_state, _), metrics = jax.lax.scan(
        epoch, (params, opt_state, jnp.asarray(False)), keys)
    names = ("loss", "policy_loss", "value_loss", "entropy_loss", "approx_kl",
             "clip_fraction", "applied")
    return params, opt_state, {k: v.reshape(-1) for k, v in zip(names, metrics, strict=True)}


class RolloutArrays:
    """One rollout as numpy arrays (step, env, ...) and its GAE advantages and returns."""

    def __init__(self, n_steps: int, n_envs: int, obs_dim: int, action_dim: int) -> None:
        self.n_steps, self.n_envs = n_steps, n_envs
        self.obs = np.zeros((n_steps, n_envs, obs_dim), np.float32)
        self.actions = np.zeros((n_steps, n_envs, action_dim), np.float32)
        self.rewards = np.zeros((n_steps, n_envs), np.float32)
        self.episode_starts = np.zeros((n_steps, n_envs), np.float32)
        self.values = np.zeros((n_steps, n_envs), np.float32)
        self.log_probs = np.zeros((n_steps, n_envs), np.float32)
        self.advantages = np.zeros((n_steps, n_envs), np.float32)
        self.returns = np.zeros((n_steps, n_envs), np.float32)
        self.pos = 0

    def reset(self) -> None:
        self.pos = 0

    def add(self, obs, actions, rewards, episode_starts, values, log_probs) -> None:
        i = self.pos
        self.obs[i], self.actions[i], self.rewards[i] = obs, actions, rewards
        self.episode_starts[i], self.values[i], self.log_probs[i] = (episode_starts, values,
                                                                     log_probs)
        self.pos += 1

    def compute_returns_and_advantage(self, last_values: np.ndarray, dones: np.ndarray,
                                      gamma: float, gae_lambda: float) -> None:
        """GAE(lambda) as SB3's ``RolloutBuffer`` computes it (timeouts already bootstrapped
        into the rewards)."""
        last_gae = np.zeros(self.n_envs, np.float32)
        for t in reversed(range(self.n_steps)):
            if t == self.n_steps - 1:
                next_non_terminal = 1.0 - dones.astype(np.float32)
                next_values = last_values
            else:
                next_non_terminal = 1.0 - self.episode_starts[t + 1]
                next_values = self.values[t + 1]
            delta = self.rewards[t] + gamma * next_values * next_non_terminal - self.values[t]
            last_gae = delta + gamma * gae_lambda * next_non_terminal * last_gae
            self.advantages[t] = last_gae
        self.returns[:] = self.advantages + self.values

    def flat(self) -> dict[str, np.ndarray]:
        def rows(a):
            return a.reshape(self.n_steps * self.n_envs, *a.shape[2:])
        return {"obs": rows(self.obs), "actions": rows(self.actions),
                "log_probs": rows(self.log_probs), "advantages": rows(self.advantages),
                "returns": rows(self.returns)}


class SbxPPO(_SbxPPO):
    """PPO (SB3's algorithm and API, SBX's JAX base) with a fused rollout and update."""

    policy_aliases = {"MlpPolicy": JaxActorCriticPolicy}  # noqa: RUF012
    policy: JaxActorCriticPolicy
    #: update rollout k while rollout k+1 is collected (acting one update behind)
    overlap: bool = False

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        obs_dim = int(np.prod(self.observation_space.shape))
        act_dim = int(np.prod(self.action_space.shape))
        if getattr(self, "policy", None) is None:
            self.policy = self.policy_class(self.observation_space, self.action_space,
                                            self.lr_schedule, **self.policy_kwargs)
            self.key = self.policy.build(self.key)
            self.policy.opt_state = _optimizer(self.max_grad_norm).init(self.policy.params)
        self.rollout_buffer = RolloutArrays(self.n_steps, self.n_envs, obs_dim, act_dim)
        # as SB3's PPO: the clip range is a schedule of the progress remaining
        self.clip_range = FloatSchedule(self.clip_range)
        self._compile()

    def _compile(self) -> None:
        nets = self.policy.nets
        self._act = jax.jit(partial(act, nets))
        self._update = jax.jit(partial(ppo_update, nets), static_argnames=(
            "n_epochs", "batch_size", "normalize_advantage", "early_stop"))

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "rollout_buffer", "_act", "_update",
                "_pending"]

    # --- the rollout ---------------------------------------------------------------------

    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        assert self._last_obs is not None, "No previous observation was provided"
        policy = self.policy
        low, high = self.action_space.low, self.action_space.high
        key = jnp.asarray(self.key)
        rollout_buffer.reset()
        callback.on_rollout_start()
        n_steps = 0
        padded = np.zeros((env.num_envs, rollout_buffer.obs.shape[2]), np.float32)
        new_obs = dones = None
        while n_steps < n_rollout_steps:
            key, actions, log_probs, values = self._act(policy.params, self._last_obs, key)
            actions = np.asarray(actions)
            log_probs = np.asarray(log_probs)
            values = np.asarray(values)
            clipped_actions = np.clip(actions, low, high)
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if callback.on_step() is False:
                self.key = key
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            # timeouts: bootstrap with the value of the terminal observation (SB3 #633)
            timed_out = [i for i in np.flatnonzero(dones)
                         if infos[i].get("TimeLimit.truncated", False)
                         and infos[i].get("terminal_observation") is not None]
            if timed_out:
                padded[: len(timed_out)] = np.stack(
                    [infos[i]["terminal_observation"] for i in timed_out])
                rewards = np.array(rewards, np.float32)
                rewards[timed_out] += self.gamma * policy.value(padded)[: len(timed_out)]
            rollout_buffer.add(self._last_obs, actions, rewards, self._last_episode_starts,
                               values, log_probs)
            self._last_obs = new_obs
            self._last_episode_starts = dones
        self.key = key
        rollout_buffer.compute_returns_and_advantage(policy.value(new_obs), dones,
                                                     self.gamma, self.gae_lambda)
        callback.on_rollout_end()
        return True

    # --- the update ----------------------------------------------------------------------

    def train(self) -> None:
        self._finish_update()  # an overlapped update of the rollout before: apply it now
        policy = self.policy
        lr = float(self.lr_schedule(self._current_progress_remaining))
        clip_range = float(self.clip_range(self._current_progress_remaining))
        self.key, update_key = jax.random.split(self.key)
        # dispatched asynchronously: XLA runs it while Python goes on
        params, opt_state, data = policy.params, policy.opt_state, self._update_data()
        devices = jax.devices()
        if self.overlap and len(devices) > 1:
            params, opt_state, data, update_key = jax.device_put(
                (params, opt_state, data, update_key), devices[1])
        result = self._update(
            params, opt_state, update_key, data, lr,
            clip_range, float(self.ent_coef), float(self.vf_coef), float(self.max_grad_norm),
            float(self.target_kl or 0.0), n_epochs=int(self.n_epochs),
            batch_size=int(self.batch_size), normalize_advantage=bool(self.normalize_advantage),
            early_stop=self.target_kl is not None)
        explained = float(explained_variance(self.rollout_buffer.values.flatten(),
                                             self.rollout_buffer.returns.flatten()))
        self._pending = (result, lr, clip_range, explained)
        if not self.overlap:
            self._finish_update()

    def _update_data(self) -> dict[str, Any]:
        # copies: XLA may read numpy memory in place, and an overlapped update is still
        # reading while the next rollout overwrites the buffer
        flat = self.rollout_buffer.flat()
        return {k: np.array(v) for k, v in flat.items()} if self.overlap else flat

    def _finish_update(self) -> None:
        """Install the parameters of the update in flight (if any) and log its scalars."""
        pending, self._pending = getattr(self, "_pending", None), None
        if pending is None:
            return
        (params, opt_state, m), lr, clip_range, explained = pending
        if self.overlap and len(jax.devices()) > 1:
            params = jax.device_put(params, jax.devices()[0])
        self.policy.params, self.policy.opt_state = params, opt_state
        m = {k: np.asarray(v) for k, v in m.items()}
        applied = m["applied"] > 0
        n_mb = len(applied) // self.n_epochs
        last_epoch = np.zeros_like(applied)
        last_epoch[-n_mb:] = True
        # SB3's approx_kl is the last epoch's mean (the stopping minibatch's included)
        counted = applied & last_epoch
        if not applied.all():
            stop = int(np.argmin(applied))
            counted = np.zeros_like(applied)
            counted[stop - stop % n_mb: stop + 1] = True
        self._n_updates += self.n_epochs
        self.logger.record("train/learning_rate", lr)
        self.logger.record("train/entropy_loss", float(m["entropy_loss"][applied].mean()))
        self.logger.record("train/policy_gradient_loss",
                           float(m["policy_loss"][applied].mean()))
        self.logger.record("train/value_loss", float(m["value_loss"][applied].mean()))
        self.logger.record("train/approx_kl", float(m["approx_kl"][counted].mean()))
        self.logger.record("train/clip_fraction", float(m["clip_fraction"][applied].mean()))
        self.logger.record("train/loss", float(m["loss"][applied][-1]) if applied.any()
                           else float("nan"))
        self.logger.record("train/explained_variance", explained)
        self.logger.record("train/std", float(np.exp(np.asarray(self.policy.params["log_std"]))
                                              .mean()))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)

    def learn(self, *args, **kwargs):
        try:
            return super().learn(*args, **kwargs)
        finally:
            self._finish_update()

    def save(self, *args, **kwargs) -> None:
        # a checkpoint holds the newest parameters (an overlapped update finished first)
        self._finish_update()
        super().save(*args, **kwargs)


def build_sbx_ppo(venv: Any, train: Any, tensorboard_log: str | None = None,
                  actor_dim: int | None = None) -> SbxPPO:
    """``SbxPPO`` from a ``TrainConfig`` (the same recipe fields as ``build_ppo``)."""
    from ..sb3.ppo import ScaledSchedule

    model = SbxPPO(
        "MlpPolicy", venv,
        learning_rate=ScaledSchedule(train.learning_rate, train.lr_schedule),
        n_steps=train.n_steps, batch_size=train.batch_size, n_epochs=train.n_epochs,
        gamma=train.gamma, gae_lambda=train.gae_lambda, clip_range=train.clip_range,
        ent_coef=train.ent_coef, vf_coef=train.vf_coef, max_grad_norm=train.max_grad_norm,
        target_kl=train.target_kl,
        policy_kwargs={"net_arch": {"pi": list(train.net_arch), "vf": list(train.net_arch)},
                       "activation": train.activation, "log_std_init": train.log_std_init,
                       "tanh_mean": getattr(train, "action_mean", "linear") == "tanh",
                       "actor_dim": actor_dim},
        tensorboard_log=tensorboard_log, seed=train.seed, device="cpu", verbose=0,
    )
    model.overlap = bool(getattr(train, "overlap_update", False))
    return model
