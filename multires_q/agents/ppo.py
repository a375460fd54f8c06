"""PPO on the continuous-shape task, PureJaxRL style: the whole training run is one jitted scan.

`make_train(env, env_params, cfg)` returns `(actor, train)`, with `train(key, params) ->
TrainOutput` for one seed and one set of traced hyperparameters, as `multires_q.agents.dqn`
does: `jax.jit(jax.vmap(train))(keys, params)` trains every seed (and, for a sweep, every
setting of the traced hyperparameters) in one compiled call. As in PureJaxRL's `ppo.py`:
`num_envs` environments stepped together through the gymnax interface (auto-reset), rollouts
of `num_steps` steps, generalized advantage estimation, `update_epochs` epochs of
`num_minibatches` minibatches of the clipped surrogate objective with a clipped value loss
and an entropy bonus, Adam with global-norm gradient clipping and a linearly annealed
learning rate (an optax schedule), separate tanh MLPs for the policy and the value with
orthogonal initialisation. Two deliberate differences: a truncated episode (the step cap)
bootstraps from the value of its true last observation (`info["final_observation"]`) rather
than being treated as terminal; and the policy's parameters are kept at `chunks` evenly
spaced points of the run, so the tabular agents' Monte Carlo test (`evaluate.success_rate`,
greedy on the policy's logits) draws a learning curve afterwards.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.linen.initializers import constant, orthogonal

from multires_q.core.errors import ConfigError

if TYPE_CHECKING:
    from gymnax.environments import environment


class TrainConfig(NamedTuple):
    """Static settings (shapes and loop bounds): one compile per distinct value."""

    num_envs: int  # environments stepped side by side
    num_steps: int  # rollout length per environment between updates
    total_steps: int  # transitions per seed (a multiple of num_envs * num_steps * chunks)
    chunks: int  # policy snapshots kept, evenly spaced in transitions
    update_epochs: int  # passes over each rollout
    num_minibatches: int  # minibatches per pass (must divide num_envs * num_steps)
    hidden: tuple[int, ...]  # MLP widths (policy and value alike)

    @property
    def updates(self) -> int:
        """Rollout-and-update iterations per seed."""
        return self.total_steps // (self.num_envs * self.num_steps)

    @property
    def updates_per_chunk(self) -> int:
        return self.updates // self.chunks


class PPOParams(NamedTuple):
    """Traced hyperparameters (vmappable: a sweep over them is one compile)."""

    learning_rate: float | jax.Array  # Adam's, annealed linearly to 0 when anneal_lr = 1
    anneal_lr: float | jax.Array  # 1: linear anneal over the run; 0: constant
    gamma: float | jax.Array
    gae_lambda: float | jax.Array
    clip_eps: float | jax.Array  # the surrogate's (and the value loss's) clip range
    ent_coef: float | jax.Array
    vf_coef: float | jax.Array
    max_grad_norm: float | jax.Array
    reward_scale: float | jax.Array  # rewards are multiplied by this (Eq. 13's are ~1e-3)


def _tanh_trunk(x: jax.Array, hidden: Sequence[int]) -> jax.Array:
    """The hidden tanh layers of both networks (PureJaxRL's orthogonal sqrt(2) init)."""
    for width in hidden:
        x = nn.tanh(nn.Dense(width, kernel_init=orthogonal(np.sqrt(2)),
                             bias_init=constant(0.0))(x))
    return x


class Actor(nn.Module):
    """Policy MLP obs[D] -> logits[A] (tanh hidden layers, PureJaxRL's initialisation)."""

    num_actions: int
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x):
        return nn.Dense(self.num_actions, kernel_init=orthogonal(0.01),
                        bias_init=constant(0.0))(_tanh_trunk(x, self.hidden))


class Critic(nn.Module):
    """Value MLP obs[D] -> V[] (tanh hidden layers)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x):
        return nn.Dense(1, kernel_init=orthogonal(1.0),
                        bias_init=constant(0.0))(_tanh_trunk(x, self.hidden))[..., 0]


class Transition(NamedTuple):
    """One vectorised env step of a rollout (leaves [E, ...])."""

    obs: jax.Array  # float32[E, D]
    action: jax.Array  # int32[E]
    log_prob: jax.Array  # float32[E]
    value: jax.Array  # float32[E]
    reward: jax.Array  # float32[E] scaled, plus gamma V(final obs) where truncated
    done: jax.Array  # bool[E] the episode ended (terminated or truncated)


class Runner(NamedTuple):
    """Carry of the training scan."""

    params: dict  # {"actor": ..., "critic": ...}
    opt_state: optax.OptState
    env_state: object
    obs: jax.Array  # float32[E, D]
    key: jax.Array


class TrainOutput(NamedTuple):
    """One seed's run: policy snapshots and per-chunk statistics."""

    snapshots: dict  # actor params with a leading [chunks] axis
    episodes: jax.Array  # int32[chunks] episodes finished in each chunk
    loss: jax.Array  # float32[chunks] mean total loss of the chunk's minibatches


def check_train_config(cfg: TrainConfig) -> None:
    """Eager validation (names the setting and the value)."""
    for name in ("num_envs", "num_steps", "total_steps", "chunks", "update_epochs",
                 "num_minibatches"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"ppo.{name} must be a positive integer, got {v!r}")
    per_chunk = cfg.num_envs * cfg.num_steps * cfg.chunks
    if cfg.total_steps % per_chunk:
        raise ConfigError(f"ppo.total_steps={cfg.total_steps} must be a multiple of "
                          f"ppo.num_envs x ppo.num_steps x ppo.chunks = {per_chunk}")
    if (cfg.num_envs * cfg.num_steps) % cfg.num_minibatches:
        raise ConfigError(f"ppo.num_minibatches={cfg.num_minibatches} must divide a rollout's "
                          f"ppo.num_envs x ppo.num_steps = {cfg.num_envs * cfg.num_steps} "
                          f"transitions")
    if not cfg.hidden or any(not isinstance(w, int) or w < 1 for w in cfg.hidden):
        raise ConfigError(f"ppo.hidden must be positive integers, got {list(cfg.hidden)}")


def check_params(p: PPOParams) -> None:
    """Eager validation of concrete hyperparameters (traced ones pass unchecked)."""
    ranges = {"learning_rate": (0.0, np.inf, False), "anneal_lr": (0.0, 1.0, True),
              "gamma": (0.0, 1.0, True), "gae_lambda": (0.0, 1.0, True),
              "clip_eps": (0.0, np.inf, False), "ent_coef": (0.0, np.inf, True),
              "vf_coef": (0.0, np.inf, False), "max_grad_norm": (0.0, np.inf, False),
              "reward_scale": (0.0, np.inf, False)}
    for name, (lo, hi, closed) in ranges.items():
        v = getattr(p, name)
        if isinstance(v, jax.core.Tracer):
            continue
        a = np.asarray(v, np.float64)
        ok = np.all(np.isfinite(a)) & np.all(a >= lo if closed else a > lo) & np.all(a <= hi)
        if not ok:
            bound = "[" if closed else "("
            raise ConfigError(f"ppo.{name} must be in {bound}{lo:g}, {hi:g}], got "
                              f"{a.tolist()!r}")


def gae(reward: jax.Array, value: jax.Array, done: jax.Array, last_value: jax.Array,
        gamma: float | jax.Array, lam: float | jax.Array) -> jax.Array:
    """Generalized advantage estimates A_t of a rollout (leaves [T, E]; `last_value` [E] is
    V of the observation after the last step).

    delta_t = r_t + gamma V_{t+1} (1 - d_t) - V_t, A_t = delta_t + gamma lam (1 - d_t) A_{t+1},
    with V_{t+1} the next step's value (`last_value` after the last) and d_t the end of an
    episode at step t (so nothing flows back across it).
    """
    def back(carry: tuple[jax.Array, jax.Array], t: tuple[jax.Array, jax.Array, jax.Array]
             ) -> tuple[tuple[jax.Array, jax.Array], jax.Array]:
        adv, next_value = carry
        r, v, d = t
        live = 1.0 - d.astype(v.dtype)
        delta = r + gamma * next_value * live - v
        adv = delta + gamma * lam * live * adv
        return (adv, v), adv

    _, adv = jax.lax.scan(back, (jnp.zeros_like(last_value), last_value), (reward, value, done),
                          reverse=True)
    return adv


def make_train(
    env: environment.Environment, env_params: environment.EnvParams, cfg: TrainConfig
) -> tuple[Actor, Callable[[jax.Array, PPOParams], TrainOutput]]:
    """`train(key, params: PPOParams) -> TrainOutput` for one seed (vmap it, then jit).

    Args:
      env: a gymnax environment (observations float[D], discrete actions) whose `step` puts
        the true last observation of an ended episode in `info["final_observation"]`;
      env_params: its parameters; cfg: the static settings.

    Returns:
      (actor, train); `actor.apply(snapshot, obs)` gives the policy's logits.
    """
    check_train_config(cfg)
    num_actions = env.action_space(env_params).n
    obs_dim = env.observation_space(env_params).shape[0]
    actor, critic = Actor(num_actions, tuple(cfg.hidden)), Critic(tuple(cfg.hidden))
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    batch = cfg.num_envs * cfg.num_steps
    minibatch = batch // cfg.num_minibatches
    grad_steps = cfg.updates * cfg.update_epochs * cfg.num_minibatches

    def train(key: jax.Array, p: PPOParams) -> TrainOutput:
        """One seed's whole PPO run."""
        check_params(p)
        p = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), p)  # a float64 sweep's too
        key, actor_key, critic_key, env_key = jax.random.split(key, 4)
        dummy = jnp.zeros((obs_dim,), jnp.float32)
        params = {"actor": actor.init(actor_key, dummy), "critic": critic.init(critic_key, dummy)}
        schedule = optax.linear_schedule(p.learning_rate, p.learning_rate * (1.0 - p.anneal_lr),
                                         grad_steps)
        tx = optax.chain(optax.clip_by_global_norm(p.max_grad_norm),
                         optax.adam(schedule, eps=1e-5))
        obs, env_state = reset(jax.random.split(env_key, cfg.num_envs), env_params)
        runner = Runner(params, tx.init(params), env_state, obs, key)

        def env_step(r: Runner, _: None) -> tuple[Runner, tuple[Transition, jax.Array]]:
            """Sample an action in every env from the policy, step, record."""
            key, action_key, step_key = jax.random.split(r.key, 3)
            logits = actor.apply(r.params["actor"], r.obs)
            value = critic.apply(r.params["critic"], r.obs)
            action = jax.random.categorical(action_key, logits).astype(jnp.int32)
            log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], 1)[:, 0]
            obs, env_state, reward, terminated, truncated, info = step(
                jax.random.split(step_key, cfg.num_envs), r.env_state, action, env_params)
            # The step cap is not the end of the task: bootstrap from where it cut.
            cut = truncated & ~terminated
            final_value = critic.apply(r.params["critic"], info["final_observation"])
            reward = p.reward_scale * reward.astype(jnp.float32) + jnp.where(
                cut, p.gamma * final_value, 0.0)
            t = Transition(r.obs, action, log_prob, value, reward, terminated | truncated)
            return r._replace(env_state=env_state, obs=obs, key=key), (
                t, jnp.sum(terminated | truncated, dtype=jnp.int32))

        def advantages(traj: Transition, last_value: jax.Array) -> tuple[jax.Array, jax.Array]:
            """GAE over the rollout [T, E], and the value targets (advantage + value)."""
            adv = gae(traj.reward, traj.value, traj.done, last_value, p.gamma, p.gae_lambda)
            return adv, adv + traj.value

        def loss_fn(params: dict, mb: tuple[Transition, jax.Array, jax.Array]) -> jax.Array:
            """Clipped surrogate + vf_coef x clipped value loss - ent_coef x entropy."""
            t, adv, target = mb
            logits = actor.apply(params["actor"], t.obs)
            logp_all = jax.nn.log_softmax(logits)
            logp = jnp.take_along_axis(logp_all, t.action[:, None], 1)[:, 0]
            value = critic.apply(params["critic"], t.obs)
            v_clipped = t.value + jnp.clip(value - t.value, -p.clip_eps, p.clip_eps)
            v_loss = 0.5 * jnp.mean(jnp.maximum((value - target) ** 2,
                                                (v_clipped - target) ** 2))
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            ratio = jnp.exp(logp - t.log_prob)
            surrogate = jnp.minimum(ratio * adv,
                                    jnp.clip(ratio, 1.0 - p.clip_eps, 1.0 + p.clip_eps) * adv)
            entropy = -jnp.mean(jnp.sum(jnp.exp(logp_all) * logp_all, axis=-1))
            return -jnp.mean(surrogate) + p.vf_coef * v_loss - p.ent_coef * entropy

        def update(r: Runner, _: None) -> tuple[Runner, tuple[jax.Array, jax.Array]]:
            """One rollout of num_steps, then update_epochs epochs of minibatch steps."""
            r, (traj, ended) = jax.lax.scan(env_step, r, None, cfg.num_steps)
            last_value = critic.apply(r.params["critic"], r.obs)
            adv, target = advantages(traj, last_value)
            flat = jax.tree.map(lambda x: x.reshape((batch, *x.shape[2:])), (traj, adv, target))

            def epoch(carry: tuple[dict, optax.OptState, jax.Array], _: None):
                params, opt_state, key = carry
                key, perm_key = jax.random.split(key)
                perm = jax.random.permutation(perm_key, batch)
                mbs = jax.tree.map(lambda x: x[perm].reshape(
                    (cfg.num_minibatches, minibatch, *x.shape[1:])), flat)

                def minibatch_step(c: tuple[dict, optax.OptState], mb):
                    params, opt_state = c
                    loss, grads = jax.value_and_grad(loss_fn)(params, mb)
                    updates, opt_state = tx.update(grads, opt_state, params)
                    return (optax.apply_updates(params, updates), opt_state), loss

                (params, opt_state), losses = jax.lax.scan(minibatch_step, (params, opt_state),
                                                           mbs)
                return (params, opt_state, key), losses

            key, epoch_key = jax.random.split(r.key)
            (params, opt_state, _), losses = jax.lax.scan(
                epoch, (r.params, r.opt_state, epoch_key), None, cfg.update_epochs)
            r = r._replace(params=params, opt_state=opt_state, key=key)
            return r, (jnp.sum(ended), jnp.mean(losses))

        def chunk(r: Runner, _: None) -> tuple[Runner, tuple[dict, jax.Array, jax.Array]]:
            """`updates_per_chunk` updates, then a snapshot of the policy."""
            r, (episodes, loss) = jax.lax.scan(update, r, None, cfg.updates_per_chunk)
            return r, (r.params["actor"], jnp.sum(episodes), jnp.mean(loss))

        _, (snapshots, episodes, loss) = jax.lax.scan(chunk, runner, None, cfg.chunks)
        return TrainOutput(snapshots, episodes, loss)

    return actor, train


def transitions_at_snapshots(cfg: TrainConfig) -> list[int]:
    """Environment transitions per seed at each snapshot."""
    per = cfg.updates_per_chunk * cfg.num_envs * cfg.num_steps
    return [per * (i + 1) for i in range(cfg.chunks)]
