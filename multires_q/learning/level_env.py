"""The morphing-airfoil environment on one grid level: pure `reset`/`step` over precomputed tables.

A level is fully described by `LevelTables`: the lift coefficient at every vertex, the
pseudo-goals, the valid starts and the neighbour table of the 2N actions (Eq. 12). The
environment never calls the panel solver; it only gathers from these tables, so one step
is a handful of integer gathers and can be vmapped over thousands of episodes.

Episode rules:
- reaching a pseudo-goal: `terminated`, success; the reward is Eq. 13's plus
  `EnvParams.goal_reward` (0 by default);
- a step that would leave the level's region (-1) or the whole domain (-2): `terminated`,
  failure; the state stays and the reward is the Eq. 13 reward of staying (0) plus
  `EnvParams.boundary_penalty`;
- the step cap `EnvParams.max_steps`: `truncated` (a learner bootstraps through it).
`step` resets automatically: it returns the reset state as the new carry and the true
next vertex in the `Transition`, so a `lax.scan`/`while_loop` over steps never branches.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core.errors import ConfigError
from multires_q.core.rng import rank_from_bits
from multires_q.discretization.grid import LEAVES_DOMAIN

if TYPE_CHECKING:
    import numpy.typing as npt

    from multires_q.discretization.hierarchy import Level


class LevelTables(NamedTuple):
    """One grid level as arrays (S vertices, A = 2N actions; action 2i = +h_i, 2i+1 = -h_i)."""

    cl: jax.Array  # float[S] lift coefficient c_l at every vertex
    goal: jax.Array  # bool[S] pseudo-goals (|c_l - g| within the level's band)
    start: jax.Array  # bool[S] valid starts: in the region and not a pseudo-goal
    neighbors: jax.Array  # int32[S, A] target vertex, or grid.LEAVES_REGION / LEAVES_DOMAIN


class EnvParams(NamedTuple):
    """Traced environment parameters (safe to vmap over); defaults: `adapter.env_params`."""

    goal: float | jax.Array  # g in Eq. 13 (target c_l)
    boundary_penalty: float | jax.Array  # added to the reward of a boundary step
    max_steps: int | jax.Array  # step cap per episode (truncation, not terminal)
    # Added to the reward of a step onto a pseudo-goal (0: Eq. 13 alone). With a capped area of
    # interest it is what draws an agent along the goal surface into the patch.
    goal_reward: float | jax.Array = 0.0


class EnvState(NamedTuple):
    """Where one episode is: the current vertex and the steps taken so far."""

    vertex: jax.Array  # int32[] current vertex index
    t: jax.Array  # int32[] steps taken in this episode


class Transition(NamedTuple):
    """What one step did; `next_obs` is the true next vertex (before any auto-reset)."""

    obs: jax.Array  # int32[] vertex before the step
    action: jax.Array  # int32[]
    reward: jax.Array  # float[] Eq. 13 (+ boundary_penalty on a boundary step)
    next_obs: jax.Array  # int32[] vertex after the step (== obs on a boundary step)
    terminated: jax.Array  # bool[] pseudo-goal reached or boundary hit: do not bootstrap
    truncated: jax.Array  # bool[] step cap reached and not terminated: bootstrap
    success: jax.Array  # bool[] a pseudo-goal was reached
    left_domain: jax.Array  # bool[] the step tried to leave the whole domain (-2)


class Move(NamedTuple):
    """The deterministic part of a step (Eq. 12), shared by the learner and the evaluator."""

    next_vertex: jax.Array  # int32[] target, or the same vertex if the step is blocked
    blocked: jax.Array  # bool[] the step would leave the region or the domain
    left_domain: jax.Array  # bool[] the step would leave the whole domain
    reached_goal: jax.Array  # bool[] the target is a pseudo-goal


class Env(NamedTuple):
    """Pure function pair of one level (gymnax-style)."""

    reset: Callable[[jax.Array, EnvParams], EnvState]
    step: Callable[[jax.Array, EnvState, jax.Array, EnvParams], tuple[EnvState, Transition]]


def make_tables(cl: npt.ArrayLike, goal: npt.ArrayLike, region: npt.ArrayLike,
                neighbors: npt.ArrayLike, *, cl_dtype: npt.DTypeLike = np.float32) -> LevelTables:
    """Build `LevelTables` from NumPy arrays, validating eagerly.

    Args:
      cl: float[S] lift coefficient per vertex.
      goal: bool[S] pseudo-goals.
      region: bool[S] vertices inside this level's region (all True for a box level).
      neighbors: int[S, A] Eq. 12 targets; -1 = leaves the region, -2 = leaves the domain.
      cl_dtype: dtype of the stored c_l (float32 default; float64 needs jax_enable_x64).

    Returns:
      LevelTables with `start = region & ~goal` and int32 neighbours.
    """
    cl = np.asarray(cl)
    goal = np.asarray(goal, dtype=bool)
    region = np.asarray(region, dtype=bool)
    neighbors = np.asarray(neighbors)
    if cl.ndim != 1:
        raise ConfigError(f"cl must be 1-D [S], got shape {cl.shape}")
    s = cl.shape[0]
    if goal.shape != (s,) or region.shape != (s,):
        raise ConfigError(
            f"goal {goal.shape} and region {region.shape} must both have shape ({s},) like cl"
        )
    if neighbors.ndim != 2 or neighbors.shape[0] != s or neighbors.shape[1] % 2:
        raise ConfigError(f"neighbors must be [S={s}, 2N], got shape {neighbors.shape}")
    if neighbors.size and (neighbors.min() < LEAVES_DOMAIN or neighbors.max() >= s):
        raise ConfigError(
            f"neighbors entries must be in [-2, {s}), got [{neighbors.min()}, {neighbors.max()}]"
        )
    if not np.all(np.isfinite(cl)):
        raise ConfigError("cl has non-finite entries")
    start = region & ~goal
    if not start.any():
        raise ConfigError("start: no vertex is in the region and not a pseudo-goal")
    if not (goal & region).any():
        raise ConfigError("goal: no pseudo-goal inside the region (goal band holds no vertex)")
    return LevelTables(
        cl=jnp.asarray(cl, dtype=cl_dtype),
        goal=jnp.asarray(goal),
        start=jnp.asarray(start),
        neighbors=jnp.asarray(neighbors, dtype=jnp.int32),
    )


def level_tables(level: Level) -> LevelTables:
    """`LevelTables` of a hierarchy level (`hierarchy.Level`: c_l and goals per state, Eq. 12)."""
    every = np.ones(level.n_states, dtype=bool)  # a level's states are its region
    return make_tables(level.cl, level.pseudo_goals, every, level.neighbors())


def pad_tables(tables: LevelTables, num_states: int) -> LevelTables:
    """Pad a level to `num_states` vertices so levels of different sizes share one compile.

    Padding vertices are never starts or goals and every step from them leaves the domain;
    no episode or evaluation run ever reaches them, so learning and evaluation results are
    unchanged (given the same keys), and their Q rows stay at their initial value.
    Slice `q[..., :S, :]` to get the real table back.
    """
    s = tables.goal.shape[0]
    if num_states < s:
        raise ConfigError(f"num_states ({num_states}) must be >= the level's {s} vertices")
    extra = num_states - s
    return LevelTables(
        cl=jnp.pad(tables.cl, (0, extra)),
        goal=jnp.pad(tables.goal, (0, extra)),
        start=jnp.pad(tables.start, (0, extra)),
        neighbors=jnp.pad(tables.neighbors, ((0, extra), (0, 0)), constant_values=LEAVES_DOMAIN),
    )


def step_cap(shape: Sequence[int], factor: float) -> int:
    """Step cap = `factor` x the grid diameter in steps, sum of (n_i - 1), rounded (>= 1)."""
    return max(1, int(round(factor * sum(int(n) - 1 for n in shape))))


def start_indices(tables: LevelTables) -> tuple[jax.Array, jax.Array]:
    """The start vertices as a fixed-size list: (int32[S] indices, padded with 0; int32 count).

    O(S); call it once per trace, outside any step loop (`make_env` does).
    """
    num_states = tables.start.shape[0]
    index = jnp.nonzero(tables.start, size=num_states, fill_value=0)[0].astype(jnp.int32)
    return index, jnp.sum(tables.start, dtype=jnp.int32)


def move(tables: LevelTables, vertex: jax.Array, action: jax.Array) -> Move:
    """Apply action `action` at `vertex` (Eq. 12), blocking steps that leave the region.

    Args:
      tables: the level; vertex, action: int32[].

    Returns:
      Move of the step (leaves []).
    """
    target = tables.neighbors[vertex, action]
    blocked = target < 0
    next_vertex = jnp.where(blocked, vertex, target).astype(jnp.int32)
    reached_goal = ~blocked & tables.goal[next_vertex]
    return Move(next_vertex, blocked, target == LEAVES_DOMAIN, reached_goal)


def step_to(
    tables: LevelTables, state: EnvState, action: jax.Array, params: EnvParams, fresh: EnvState
) -> tuple[EnvState, Transition]:
    """`Env.step` with the reset state supplied: one Eq. 12 step, Eq. 13 reward, auto-reset.

    The learner calls this directly with `fresh` built from its own draws; `Env.step`
    builds `fresh` with `Env.reset(key)`.

    Args:
      tables: the level; state, fresh: one episode's (leaves int32[]); action: int32[].

    Returns:
      (new state, Transition), leaves [] (one episode; the learner vmaps it).
    """
    action = jnp.asarray(action, jnp.int32)
    m = move(tables, state.vertex, action)
    g = jnp.asarray(params.goal, tables.cl.dtype)
    # Eq. 13: r = |g - c_{n-1}| - |g - c_n|; 0 when the state stays (blocked step).
    eq13 = jnp.abs(g - tables.cl[state.vertex]) - jnp.abs(g - tables.cl[m.next_vertex])
    penalty = jnp.asarray(params.boundary_penalty, tables.cl.dtype)
    reward = jnp.where(m.blocked, jnp.zeros_like(eq13) + penalty, eq13)
    bonus = jnp.asarray(params.goal_reward, tables.cl.dtype)
    reward = jnp.where(m.reached_goal, reward + bonus, reward)  # eq13 is never -0.0: + 0 is exact
    terminated = m.blocked | m.reached_goal
    t = state.t + 1
    truncated = ~terminated & (t >= params.max_steps)
    done = terminated | truncated
    moved = EnvState(vertex=m.next_vertex, t=t)
    new_state = jax.tree.map(lambda r, c: jnp.where(done, r, c), fresh, moved)
    transition = Transition(
        obs=state.vertex,
        action=action,
        reward=reward,
        next_obs=m.next_vertex,
        terminated=terminated,
        truncated=truncated,
        success=m.reached_goal,
        left_domain=m.left_domain,
    )
    return new_state, transition


def make_env(tables: LevelTables) -> Env:
    """Return `Env(reset, step)` for one level; works with concrete or traced tables.

    `reset(key, params) -> EnvState` draws a uniformly random start vertex;
    `step(key, state, action, params) -> (new_state, Transition)` moves, rewards (Eq. 13),
    ends the episode on a goal/boundary (terminated) or the cap (truncated), and on any end
    returns `reset(key, params)` as `new_state` (the key is used only for that reset).
    """
    # Loop-invariant; computed once per trace, outside any step loop.
    index, n_start = start_indices(tables)

    def reset(key: jax.Array, params: EnvParams) -> EnvState:
        """Uniformly random vertex with `start == True`."""
        del params
        rank = rank_from_bits(jax.random.bits(key, (), jnp.uint32), n_start)
        return EnvState(vertex=index[rank], t=jnp.zeros((), jnp.int32))

    def step(key: jax.Array, state: EnvState, action: jax.Array,
             params: EnvParams) -> tuple[EnvState, Transition]:
        """One Eq. 12 step with Eq. 13 reward and auto-reset from `key`."""
        return step_to(tables, state, action, params, reset(key, params))

    return Env(reset=reset, step=step)
