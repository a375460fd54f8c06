"""DQN on the continuous-shape task, PureJaxRL style: the whole training run is one jitted scan.

`make_train(env, env_params, cfg)` returns `train(key, params) -> TrainOutput` for one seed
and one set of traced hyperparameters; `jax.jit(jax.vmap(train))(keys, params)` trains all
seeds (and, for a sweep, all hyperparameter settings) in one compiled call. As in PureJaxRL's
`dqn.py`: `num_envs` environments stepped together through the gymnax interface (auto-reset),
epsilon-greedy behaviour annealed linearly, a replay buffer, Adam (optax) on the TD loss of a
small MLP (flax.linen), a target network. Two deliberate differences: the buffer stores
(obs, action, reward, next_obs, terminated) with next_obs the true next observation
(`info["final_observation"]`), so a truncated episode bootstraps from where it was cut and a
terminated one does not; and the network's parameters are kept at `chunks` evenly spaced
points of the run, so the same Monte Carlo test as the tabular agents' (`success_rate`) can
draw a learning curve afterwards.

`success_rate` is the paper's test (Sec. VI-B, as `multires_q.learning.evaluate`): a random non-goal
start (the env's `reset_env`), greedy on Q with probability 1 - `random_action_prob` and a
uniformly random action of all 2N otherwise, success in the goal band, failure on a step out
of the box or at the step cap.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from multires_q.core.errors import ConfigError

if TYPE_CHECKING:
    from gymnax.environments import environment


class TrainConfig(NamedTuple):
    """Static settings (shapes and loop bounds): one compile per distinct value."""

    num_envs: int  # environments stepped side by side
    total_steps: int  # environment transitions per seed (a multiple of num_envs * chunks)
    chunks: int  # network snapshots kept, evenly spaced in transitions
    buffer_size: int  # replay buffer transitions
    batch_size: int
    learning_starts: int  # transitions before the first gradient step
    train_every: int  # vectorised env steps between gradient steps
    target_every: int  # vectorised env steps between target updates (a multiple of train_every)
    hidden: tuple[int, ...]  # MLP widths

    @property
    def steps_per_chunk(self) -> int:
        """Vectorised env steps (each `num_envs` transitions) between snapshots."""
        return self.total_steps // (self.num_envs * self.chunks)


class DQNParams(NamedTuple):
    """Traced hyperparameters (vmappable: a sweep over them is one compile)."""

    learning_rate: float | jax.Array
    gamma: float | jax.Array
    eps_start: float | jax.Array
    eps_end: float | jax.Array
    eps_decay_steps: float | jax.Array  # transitions over which epsilon anneals linearly
    tau: float | jax.Array  # target update: target <- tau * online + (1 - tau) * target
    reward_scale: float | jax.Array  # rewards are multiplied by this in the TD target


class QNetwork(nn.Module):
    """MLP obs[D] -> Q[A] with ReLU hidden layers."""

    num_actions: int
    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.num_actions)(x)


class Buffer(NamedTuple):
    """Circular replay buffer of transitions."""

    obs: jax.Array  # float32[B, D]
    action: jax.Array  # int32[B]
    reward: jax.Array  # float32[B]
    next_obs: jax.Array  # float32[B, D]
    terminated: jax.Array  # bool[B]
    size: jax.Array  # int32[] filled entries
    pos: jax.Array  # int32[] next write index


class Runner(NamedTuple):
    """Carry of the training scan."""

    params: dict
    target: dict
    opt_state: optax.OptState
    buffer: Buffer
    env_state: object
    obs: jax.Array  # float32[E, D]
    step: jax.Array  # int32[] vectorised env steps so far
    key: jax.Array


class TrainOutput(NamedTuple):
    """One seed's run: network snapshots and per-chunk statistics."""

    snapshots: dict  # network params with a leading [chunks] axis
    episodes: jax.Array  # int32[chunks] episodes finished in each chunk
    loss: jax.Array  # float32[chunks] mean TD loss of the chunk's gradient steps


def check_train_config(cfg: TrainConfig) -> None:
    """Eager validation (names the setting and the value)."""
    for name in ("num_envs", "total_steps", "chunks", "buffer_size", "batch_size",
                 "train_every", "target_every"):
        v = getattr(cfg, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ConfigError(f"dqn.{name} must be a positive integer, got {v!r}")
    if cfg.total_steps % (cfg.num_envs * cfg.chunks):
        raise ConfigError(f"dqn.total_steps={cfg.total_steps} must be a multiple of "
                          f"dqn.num_envs x dqn.chunks = {cfg.num_envs * cfg.chunks}")
    if not isinstance(cfg.learning_starts, int) or cfg.learning_starts < cfg.batch_size:
        raise ConfigError(f"dqn.learning_starts must be an integer >= dqn.batch_size "
                          f"({cfg.batch_size}), got {cfg.learning_starts!r}")
    if cfg.steps_per_chunk % cfg.train_every or cfg.target_every % cfg.train_every:
        raise ConfigError(f"dqn.train_every={cfg.train_every} must divide the env steps per "
                          f"snapshot ({cfg.steps_per_chunk}) and dqn.target_every="
                          f"{cfg.target_every}")
    if cfg.buffer_size < cfg.batch_size:
        raise ConfigError(f"dqn.buffer_size={cfg.buffer_size} must be >= dqn.batch_size")
    if not cfg.hidden or any(not isinstance(w, int) or w < 1 for w in cfg.hidden):
        raise ConfigError(f"dqn.hidden must be positive integers, got {list(cfg.hidden)}")


def epsilon(p: DQNParams, transitions: int | jax.Array) -> jax.Array:
    """Linear anneal from eps_start to eps_end over eps_decay_steps transitions, then held.

    Args:
      p: the hyperparameters; transitions: transitions so far, int[] (or any shape).

    Returns:
      epsilon, shaped like `transitions`.
    """
    frac = jnp.clip(transitions / jnp.maximum(p.eps_decay_steps, 1.0), 0.0, 1.0)
    return p.eps_start + frac * (p.eps_end - p.eps_start)


def make_train(
    env: environment.Environment, env_params: environment.EnvParams, cfg: TrainConfig
) -> tuple[QNetwork, Callable[[jax.Array, DQNParams], TrainOutput]]:
    """`train(key, params: DQNParams) -> TrainOutput` for one seed (vmap it, then jit).

    Args:
      env: a gymnax environment (observations float[D], discrete actions); env_params: its
        parameters; cfg: the static settings.

    Returns:
      (network, train); `train(key, params)` takes one typed key [] and returns the
      TrainOutput of one seed (leaves [chunks, ...]).
    """
    check_train_config(cfg)
    num_actions = env.action_space(env_params).n
    obs_dim = env.observation_space(env_params).shape[0]
    network = QNetwork(num_actions, tuple(cfg.hidden))
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def train(key: jax.Array, p: DQNParams) -> TrainOutput:
        """One seed's whole DQN run."""
        key, init_key, env_key = jax.random.split(key, 3)
        params = network.init(init_key, jnp.zeros((obs_dim,), jnp.float32))
        tx = optax.chain(optax.scale_by_adam(), optax.scale_by_learning_rate(p.learning_rate))
        obs, env_state = reset(jax.random.split(env_key, cfg.num_envs), env_params)
        b = cfg.buffer_size
        buffer = Buffer(obs=jnp.zeros((b, obs_dim), jnp.float32),
                        action=jnp.zeros((b,), jnp.int32), reward=jnp.zeros((b,), jnp.float32),
                        next_obs=jnp.zeros((b, obs_dim), jnp.float32),
                        terminated=jnp.zeros((b,), bool), size=jnp.int32(0), pos=jnp.int32(0))
        runner = Runner(params, params, tx.init(params), buffer, env_state, obs, jnp.int32(0), key)

        def td_loss(params: dict, target: dict, batch: Buffer) -> jax.Array:
            """Huber TD loss of Q(s, a) against r + gamma (1 - terminated) max_a' Q_target."""
            q_next = jnp.max(network.apply(target, batch.next_obs), axis=-1)
            y = p.reward_scale * batch.reward + p.gamma * (1.0 - batch.terminated) * q_next
            q = jnp.take_along_axis(network.apply(params, batch.obs),
                                    batch.action[:, None], axis=-1)[:, 0]
            return jnp.mean(optax.huber_loss(q, jax.lax.stop_gradient(y)))

        def learn(r: Runner, key: jax.Array) -> tuple[Runner, jax.Array]:
            """One Adam step on a uniform minibatch of the buffer."""
            idx = jax.random.randint(key, (cfg.batch_size,), 0, r.buffer.size)
            batch = jax.tree.map(lambda x: x[idx], r.buffer._replace(size=None, pos=None))
            loss, grads = jax.value_and_grad(td_loss)(r.params, r.target, batch)
            updates, opt_state = tx.update(grads, r.opt_state, r.params)
            return r._replace(params=optax.apply_updates(r.params, updates),
                              opt_state=opt_state), loss

        def env_step(r: Runner, _: None) -> tuple[Runner, jax.Array]:
            """Act epsilon-greedily in every env and store the transitions."""
            key, explore_key, action_key, step_key = jax.random.split(r.key, 4)
            greedy = jnp.argmax(network.apply(r.params, r.obs), axis=-1)
            explore = jax.random.uniform(explore_key, (cfg.num_envs,)) < epsilon(
                p, r.step * cfg.num_envs)
            random_action = jax.random.randint(action_key, (cfg.num_envs,), 0, num_actions)
            action = jnp.where(explore, random_action, greedy).astype(jnp.int32)
            obs, env_state, reward, terminated, truncated, info = step(
                jax.random.split(step_key, cfg.num_envs), r.env_state, action, env_params)
            at = (r.buffer.pos + jnp.arange(cfg.num_envs)) % cfg.buffer_size
            buf = r.buffer
            buf = Buffer(obs=buf.obs.at[at].set(r.obs), action=buf.action.at[at].set(action),
                         reward=buf.reward.at[at].set(reward.astype(jnp.float32)),
                         next_obs=buf.next_obs.at[at].set(info["final_observation"]),
                         terminated=buf.terminated.at[at].set(terminated),
                         size=jnp.minimum(buf.size + cfg.num_envs, cfg.buffer_size),
                         pos=(buf.pos + cfg.num_envs) % cfg.buffer_size)
            r = r._replace(buffer=buf, env_state=env_state, obs=obs, step=r.step + 1, key=key)
            return r, jnp.sum(terminated | truncated, dtype=jnp.int32)

        def iteration(r: Runner,
                      _: None) -> tuple[Runner, tuple[jax.Array, jax.Array, jax.Array]]:
            """`train_every` env steps, one gradient step (once learning has started), and the
            target update when due. Static schedule: no `cond` (under vmap it runs both)."""
            r, episodes = jax.lax.scan(env_step, r, None, cfg.train_every)
            key, learn_key = jax.random.split(r.key)
            learned, loss = learn(r._replace(key=key), learn_key)
            started = r.step * cfg.num_envs >= cfg.learning_starts
            r = jax.tree.map(lambda new, old: jnp.where(started, new, old), learned,
                             r._replace(key=key))
            due = r.step % cfg.target_every == 0
            target = optax.incremental_update(r.params, r.target, p.tau)
            r = r._replace(target=jax.tree.map(lambda new, old: jnp.where(due, new, old),
                                               target, r.target))
            return r, (jnp.sum(episodes), jnp.where(started, loss, 0.0), started)

        def chunk(r: Runner, _: None) -> tuple[Runner, tuple[dict, jax.Array, jax.Array]]:
            """`steps_per_chunk` env steps, then a snapshot of the online network."""
            r, (episodes, loss, started) = jax.lax.scan(
                iteration, r, None, cfg.steps_per_chunk // cfg.train_every)
            mean_loss = jnp.sum(loss) / jnp.maximum(jnp.sum(started), 1)
            return r, (r.params, jnp.sum(episodes), mean_loss)

        _, (snapshots, episodes, loss) = jax.lax.scan(chunk, runner, None, cfg.chunks)
        return TrainOutput(snapshots, episodes, loss)

    return network, train


def transitions_at_snapshots(cfg: TrainConfig) -> list[int]:
    """Environment transitions per seed at each snapshot."""
    per = cfg.steps_per_chunk * cfg.num_envs
    return [per * (i + 1) for i in range(cfg.chunks)]


def make_success_rate(
    env: environment.Environment, env_params: environment.EnvParams, network: nn.Module,
    runs: int, random_action_prob: float,
) -> Callable[[jax.Array, dict], jax.Array]:
    """`rate(key, net_params) -> float32[]`: the Monte Carlo test of one network (vmap it):
    the success fraction of `make_test_outcomes`' runs."""
    outcomes = make_test_outcomes(env, env_params, network, runs, random_action_prob)

    def rate(key: jax.Array, net_params: dict) -> jax.Array:
        """Success fraction of `runs` test episodes of one network."""
        return jnp.mean(outcomes(key, net_params)[0], dtype=jnp.float32)

    return rate


def make_test_outcomes(
    env: environment.Environment, env_params: environment.EnvParams, network: nn.Module,
    runs: int, random_action_prob: float,
) -> Callable[[jax.Array, dict], tuple[jax.Array, ...]]:
    """`outcomes(key, net_params)`: the Monte Carlo test of one network (vmap it), run by run,
    and how each run ended.

    Returns (success bool[runs], left_domain bool[runs], face int32[runs] (2i: axis i's lower
    face, 2i + 1 its upper; -1 where the run did not leave), step_cap bool[runs], steps
    int32[runs]). `make_success_rate` is `success.mean()` of these runs.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ConfigError(f"evaluation.runs must be a positive integer, got {runs!r}")
    if not 0.0 <= float(random_action_prob) <= 1.0:
        raise ConfigError(f"evaluation.random_action_prob must be in [0, 1], got "
                          f"{random_action_prob!r}")
    num_actions = env.action_space(env_params).n
    cap = env_params.max_steps_in_episode

    def one_run(key: jax.Array, net_params: dict) -> tuple[jax.Array, ...]:
        """One test episode (a random non-goal start, then the greedy or random steps)."""
        start_key, step_key = jax.random.split(key)
        obs, state = env.reset_env(start_key, env_params)

        def cond(c: tuple) -> jax.Array:
            return ~c[2]

        def body(c: tuple) -> tuple:
            obs, state, _, _, _, _, t = c
            u_key, a_key = jax.random.split(jax.random.fold_in(step_key, t))
            greedy = jnp.argmax(network.apply(net_params, obs))
            action = jnp.where(jax.random.uniform(u_key) < random_action_prob,
                               jax.random.randint(a_key, (), 0, num_actions), greedy)
            obs, state, _, terminated, info = env.step_env(step_key, state, action, env_params)
            t = t + 1
            face = jnp.where(info["left_domain"], 2 * (action // 2) + (action % 2 == 0), -1)
            return (obs, state, terminated | (t >= cap), info["success"], info["left_domain"],
                    face.astype(jnp.int32), t)

        init = (obs, state, jnp.bool_(False), jnp.bool_(False), jnp.bool_(False),
                jnp.int32(-1), jnp.int32(0))
        _, _, _, success, left, face, t = jax.lax.while_loop(cond, body, init)
        return success, left, face, ~success & ~left, t

    def outcomes(key: jax.Array, net_params: dict) -> tuple[jax.Array, ...]:
        return jax.vmap(one_run, in_axes=(0, None))(jax.random.split(key, runs), net_params)

    return outcomes
