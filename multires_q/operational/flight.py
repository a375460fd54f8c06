"""A learned composite policy flown in time through the morphing dynamics, compiled.

The learning stage moves the airfoil vertex to vertex; here the same composite agent
(`multires_q.learning.composite`, one step of it is `evaluate.run_step`) commands vertices and an
actuator model (`operational.dynamics`) moves the continuous shape toward each command:
- a run starts at rest on a start vertex of level 1 (the Monte Carlo's start rule, drawn by
  `evaluate.run_streams`, so run r here is run r of the Monte Carlo with the same keys), or
  at any continuous shape, mapped by `crosslevel.locate` to the finest level covering it;
- at each decision the agent takes one greedy composite step (epsilon = 0, ties broken by
  the run's own draws) from its level and vertex, hand-offs included, and commands the
  coordinates of the vertex it moves to; a step out of the domain or the step cap ends the
  decisions (the command is held);
- decision "arrival": the next decision happens when every variable is within
  `arrival_tol` spacings (of the commanded level) of the command, so the shape then belongs
  to the commanded vertex and the agent's discrete path is the Monte Carlo's exactly;
  decision "interval": every `decision_interval` seconds, from the vertex of the agent's
  level nearest the current shape (the commanded vertex if that one is not in the region);
- with `tabu` = k > 0 the agent may not return to any of the last k (level, vertex) states it
  left: its greedy step is taken over the other actions (`decide_tabu`), so its state cannot
  cycle in k + 1 moves or fewer; k = 1 rules out chattering A -> B -> A on a level, and
  k >= 2M - 1 any chattering between two shapes (each is at most M states);
- c_l along the trajectory is interpolated (multilinear, or tensor-cubic where the 4^N
  stencil exists) in the finest level's plant table whose box contains the shape; `cl_fn`
  (the plant itself) checks it at sampled points (`summary.table_vs_panel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core import rng
from multires_q.core.errors import ConfigError
from multires_q.discretization import stencil
from multires_q.discretization.crosslevel import LevelMaps, locate
from multires_q.learning import evaluate
from multires_q.learning.learner import select_action
from multires_q.learning.level_env import level_tables
from multires_q.operational import dynamics
from multires_q.xla import aot

if TYPE_CHECKING:
    from multires_q.discretization.hierarchy import Level
    from multires_q.learning.level_env import LevelTables

DECISIONS = ("arrival", "interval")
CL_INTERPOLATIONS = ("linear", "cubic")
DENSE_FRAME_MAX = 1 << 22  # lattice points of the largest frame indexed densely (16 MiB)


class FlightTables(NamedTuple):
    """A hierarchy as arrays for flying: the composite engine's tables plus each grid's geometry."""

    hierarchy: evaluate.Hierarchy  # the composite engine's stacked levels
    lower: jax.Array  # float64[M, N] box lower corner of each level
    spacing: jax.Array  # float64[M, N]
    steps: jax.Array  # int32[M, N] spacings per axis (vertices - 1)
    strides: jax.Array  # int64[M, N] C-order flat-index strides of each level's lattice frame
    codes: jax.Array  # int64[M, S_max] each state's frame flat index, increasing (padding: max)
    coords: jax.Array  # float64[M, S_max, N] state coordinates (padding: 0)
    cl: jax.Array  # float64[M, S_max] panel c_l at every state (padding: 0)
    # int32[M, F_max] state index at each frame flat index (-1: none), for lookups of many
    # lattice points at once; [M, 0] when a frame is larger than DENSE_FRAME_MAX (searchsorted).
    dense: jax.Array


class FlightConfig(NamedTuple):
    """Static settings of a flight (they fix shapes or the traced program)."""

    actuator: str  # one of dynamics.ACTUATORS
    decision: str  # one of DECISIONS
    n_records: int  # samples in the history
    record_every: int  # RK4 steps between samples
    tabu: int = 0  # distinct commands just left that may not be commanded again (0: off)
    cl_interpolation: str = "linear"  # one of CL_INTERPOLATIONS (`interpolate_cl`)


class FlightParams(NamedTuple):
    """Traced settings of a flight."""

    dt: float | jax.Array  # RK4 step (s)
    arrival_tol: float | jax.Array  # arrival: tolerance in spacings of the commanded level
    decision_interval: float | jax.Array  # interval: seconds between decisions
    actuator: NamedTuple  # dynamics.LagParams or dynamics.SecondOrderParams
    cap: int | jax.Array  # decisions at most (the composite step cap)
    n_start: int | jax.Array  # start vertices of level 1 (for the draws)


class FlightState(NamedTuple):
    """Carry of one flight."""

    act: dynamics.ActuatorState
    level: jax.Array  # int32[] the agent's level (0-based)
    vertex: jax.Array  # int32[] the commanded vertex on that level
    cmd: jax.Array  # float64[N] its coordinates
    decisions: jax.Array  # int32[] decisions taken
    done: jax.Array  # bool[] no more decisions (success, failure or cap)
    success: jax.Array  # bool[] the agent reached a finest-level pseudo-goal
    since: jax.Array  # float64[] seconds since the last decision
    travel: jax.Array  # float64[N] sum |dx| so far (actuator effort)


class FlightCarry(NamedTuple):
    """Carry of `fly`: the flight and the commands it may not give again."""

    state: FlightState
    recent: jax.Array  # int32[tabu, 2] the last states left, (level, vertex), newest first


class History(NamedTuple):
    """Samples of one flight every `record_every` steps (index 0 is after the first block)."""

    x: jax.Array  # float64[T, N] shape
    cmd: jax.Array  # float64[T, N] command
    cl: jax.Array  # float64[T] interpolated c_l
    level: jax.Array  # int32[T]


def flight_tables(levels: Sequence[Level], maps: LevelMaps) -> FlightTables:
    """Stack a hierarchy (`hierarchy.Level` list) and its maps for `fly`."""
    tables = [level_tables(lv) for lv in levels]
    hierarchy = evaluate.stack_hierarchy(tables, maps.up[:-1], maps.down[1:])
    size = hierarchy.goal.shape[1]

    def pad(a: np.ndarray, fill: int | float = 0) -> np.ndarray:
        a = np.asarray(a)
        return np.pad(a, [(0, size - a.shape[0])] + [(0, 0)] * (a.ndim - 1), constant_values=fill)

    frames = [int(np.prod(lv.grid.shape)) for lv in levels]
    dense = np.full((len(levels), max(frames) if max(frames) <= DENSE_FRAME_MAX else 0), -1,
                    np.int32)
    if dense.shape[1]:
        for j, lv in enumerate(levels):
            dense[j, np.asarray(lv.states.codes)] = np.arange(lv.n_states, dtype=np.int32)
    return FlightTables(
        hierarchy=hierarchy,
        lower=jnp.asarray([lv.grid.lower for lv in levels], jnp.float64),
        spacing=jnp.asarray([lv.grid.h for lv in levels], jnp.float64),
        steps=jnp.asarray([lv.grid.steps for lv in levels], jnp.int32),
        strides=jnp.asarray(np.stack([lv.grid.strides for lv in levels]), jnp.int64),
        codes=jnp.asarray(np.stack([pad(lv.states.codes, np.iinfo(np.int64).max)
                                    for lv in levels]), jnp.int64),
        coords=jnp.asarray(np.stack([pad(lv.coords()) for lv in levels]), jnp.float64),
        cl=jnp.asarray(np.stack([pad(lv.cl) for lv in levels]), jnp.float64),
        dense=jnp.asarray(dense),
    )


def state_at(ft: FlightTables, level: int | jax.Array,
             multi: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The state of `level` at lattice multi-index `multi` int[N]: (index int32, exists bool).

    One `searchsorted` on the level's sorted frame codes (`sparse.SparseLevel.lookup`).
    """
    code = jnp.sum(multi.astype(jnp.int64) * ft.strides[level])
    codes = ft.codes[level]
    pos = jnp.minimum(jnp.searchsorted(codes, code), codes.shape[0] - 1)
    return pos.astype(jnp.int32), codes[pos] == code


def nearest_vertex(ft: FlightTables, level: int | jax.Array,
                   x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The state at `level`'s lattice point nearest x float[N] (the rule of `GridLevel.index`),
    and whether that lattice point is a state: (index int32, exists bool)."""
    u = (x - ft.lower[level]) / ft.spacing[level]
    k = jnp.clip(jnp.floor(u + 0.5), 0, ft.steps[level]).astype(jnp.int32)
    return state_at(ft, level, k)


def _linear_cl(ft: FlightTables, j: int, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Multilinear c_l of level j at x float[N], and whether x is in the box and its cell's
    2^N corners are all states of the level."""
    u = (x - ft.lower[j]) / ft.spacing[j]
    inside = jnp.all((u >= -1e-9) & (u <= ft.steps[j] + 1e-9))
    v = jnp.asarray(0.0, jnp.float64)
    for corner, weight in stencil.linear_corners(*stencil.linear_cell(u, ft.steps[j])):
        idx, exists = state_at(ft, j, corner)
        inside = inside & exists
        v = v + weight * ft.cl[j, idx]
    return v, inside


def interpolate_cl(ft: FlightTables, x: jax.Array) -> jax.Array:
    """c_l at one shape x float[N]: multilinear in the finest level whose box contains x and
    whose cell around x has all 2^N corners among its states (level 1 is a whole box)."""
    value = jnp.asarray(0.0, jnp.float64)
    for j in range(ft.lower.shape[0]):  # finer levels overwrite: the finest covering cell wins
        v, covered = _linear_cl(ft, j, x)
        value = jnp.where(covered | (j == 0), v, value)
    return value


def _cubic_cl(ft: FlightTables, j: int | jax.Array,
              x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Tensor-product cubic (4-point Lagrange per axis) c_l of level j at x float[N], and
    whether its stencil's 4^N lattice points are all states of the level (inside its box)."""
    steps = ft.steps[j]
    multi, weight = stencil.cubic_stencil((x - ft.lower[j]) / ft.spacing[j], steps)
    code = jnp.sum(multi.astype(jnp.int64) * ft.strides[j], axis=-1)
    in_frame = jnp.all(multi <= steps, axis=-1)
    if ft.dense.shape[1]:
        pos = ft.dense[j, jnp.where(in_frame, code, 0)]
        exists = pos >= 0
    else:
        codes = ft.codes[j]
        pos = jnp.minimum(jnp.searchsorted(codes, code), codes.shape[0] - 1)
        exists = codes[pos] == code
    whole = jnp.all(exists & in_frame) & jnp.all(steps >= 3)
    return jnp.sum(weight * ft.cl[j, jnp.maximum(pos, 0)]), whole


def interpolate_cl_cubic(ft: FlightTables, x: jax.Array) -> jax.Array:
    """c_l at one shape x float[N]: as `interpolate_cl` (the finest level covering x), in
    that level the tensor-cubic value wherever its 4^N stencil around x is whole.

    The error falls from O(h^2) to O(h^4) in the spacing: on the four-variable panel table the
    coarse level's multilinear error (mostly along the max-camber position) drops about tenfold.
    """
    value = jnp.asarray(0.0, jnp.float64)
    level = jnp.int32(0)
    for j in range(ft.lower.shape[0]):  # finer levels overwrite: the finest covering cell wins
        v, covered = _linear_cl(ft, j, x)
        value = jnp.where(covered | (j == 0), v, value)
        level = jnp.where(covered, j, level)
    cubic, whole = _cubic_cl(ft, level, x)
    return jnp.where(whole, cubic, value)


def _decide(ft: FlightTables, q, key, p: FlightParams, s: FlightState):
    """One greedy composite step (epsilon = 0) from (s.level, s.vertex), its draws the run's own.

    Returns (level, vertex, decisions, done, success) after the step (`evaluate.run_step`).
    """
    return evaluate.run_step(rng.run_step_words(key, s.decisions), s.decisions, s.level,
                             s.vertex, q[None], 0, ft.hierarchy, p.n_start, p.cap, jnp.float32(0.0))


def decide_tabu(ft: FlightTables, q, key, p: FlightParams, s: FlightState,
                recent: jax.Array):
    """`_decide` over the actions that lead to none of the `recent` int32[k, 2] states.

    Each action's outcome (`evaluate.apply_action`, hand-offs included) is a (level, vertex)
    state; an action that leads to a recent state is excluded from the greedy step, unless
    every action that stays in the domain does (then the step is the plain one). So from
    state s_i the next state is never s_i's k predecessors: a return to any state takes at
    least k + 2 moves.
    """
    num_actions = ft.hierarchy.neighbors.shape[2]
    d = rng.draws_from_bits(rng.run_step_words(key, s.decisions), num_actions, p.n_start)
    outcome = jax.vmap(evaluate.apply_action, in_axes=(None, None, None, 0))
    level, vertex, fail, success = outcome(ft.hierarchy, s.level, s.vertex, jnp.arange(num_actions))
    target = jnp.stack([level, vertex], axis=-1)  # [A, 2]
    banned = jnp.any(jnp.all(target[:, None] == recent[None], axis=-1), axis=-1) & ~fail
    banned = banned & ~jnp.all(banned | fail)
    row = jnp.where(banned, -jnp.inf, q[s.level, s.vertex])
    a = select_action(row, d.explore_u, d.random_action, d.tie_bits, 0.0)
    t = s.decisions + 1
    return level[a], vertex[a], t, fail[a] | success[a] | (t >= p.cap), success[a]


def fly(ft: FlightTables, q: jax.Array, key: jax.Array, state: FlightState, p: FlightParams,
        config: FlightConfig) -> tuple[FlightState, History]:
    """Fly one run: `n_records * record_every` RK4 steps with decisions on the time grid.

    Args:
      ft: the hierarchy; q: float[M, S_max, A] its stacked tables (one seed).
      key: the run's step key (`evaluate.run_streams`); state: the initial `FlightState`.
    Returns:
      (final FlightState, History with T = n_records samples).
    """
    actuator = dynamics.make_actuator(config.actuator)
    cl_at = interpolate_cl_cubic if config.cl_interpolation == "cubic" else interpolate_cl

    def step(c: FlightCarry, _: None) -> tuple[FlightCarry, None]:
        s = c.state
        h_cmd = ft.spacing[s.level]
        arrived = jnp.all(jnp.abs(s.act.x - s.cmd) <= p.arrival_tol * h_cmd)
        if config.decision == "arrival":
            due = arrived
            here = s.vertex
        else:
            due = s.since >= p.decision_interval - 1e-9 * p.dt
            near, exists = nearest_vertex(ft, s.level, s.act.x)
            here = jnp.where(exists, near, s.vertex)
        decide = due & ~s.done
        if config.tabu:
            level, vertex, t, done, success = decide_tabu(ft, q, key, p,
                                                          s._replace(vertex=here), c.recent)
        else:
            level, vertex, t, done, success = _decide(ft, q, key, p, s._replace(vertex=here))
        level = jnp.where(decide, level, s.level)
        vertex = jnp.where(decide, vertex, s.vertex)
        cmd = jnp.where(decide, ft.coords[level, vertex], s.cmd)
        recent = c.recent
        if config.tabu:  # the state just left becomes the newest recent one
            left = jnp.stack([s.level, here])
            moved = decide & ((level != s.level) | (vertex != here))
            recent = jnp.where(moved, jnp.concatenate([left[None], recent[:-1]]), recent)
        act = dynamics.actuator_step(actuator, p.actuator, s.act, cmd, p.dt)
        s = FlightState(
            act=act, level=level, vertex=vertex, cmd=cmd,
            decisions=jnp.where(decide, t, s.decisions),
            done=s.done | (decide & done), success=s.success | (decide & success),
            since=jnp.where(decide, 0.0, s.since) + p.dt,
            travel=s.travel + jnp.abs(act.x - s.act.x))
        return FlightCarry(s, recent), None

    def block(c: FlightCarry, _: None) -> tuple[FlightCarry, History]:
        c, _ = jax.lax.scan(step, c, None, length=config.record_every)
        s = c.state
        return c, History(s.act.x, s.cmd, cl_at(ft, s.act.x), s.level)

    recent = jnp.full((config.tabu, 2), -1, jnp.int32)
    carry, history = jax.lax.scan(block, FlightCarry(state, recent), None,
                                  length=config.n_records)
    return carry.state, history


def initial_state(ft: FlightTables, actuator: str, level: jax.typing.ArrayLike,
                  vertex: jax.typing.ArrayLike,
                  x0: jax.typing.ArrayLike | None = None) -> FlightState:
    """A run at rest at x0 (default: the vertex's coordinates) with (level, vertex) commanded.

    Args:
      level, vertex: int32[] the commanded state; x0: float[N] the shape at rest, or None.

    Returns:
      FlightState of one run (leaves [] or [N]).
    """
    level = jnp.asarray(level, jnp.int32)
    vertex = jnp.asarray(vertex, jnp.int32)
    cmd = ft.coords[level, vertex]
    x0 = cmd if x0 is None else jnp.asarray(x0, jnp.float64)
    n = ft.lower.shape[1]
    return FlightState(
        act=dynamics.make_actuator(actuator).init(x0), level=level, vertex=vertex, cmd=cmd,
        decisions=jnp.int32(0), done=jnp.asarray(False), success=jnp.asarray(False),
        since=jnp.asarray(0.0, jnp.float64), travel=jnp.zeros(n, jnp.float64))


def continue_state(ft: FlightTables, end: FlightState, level: jax.typing.ArrayLike,
                   vertex: jax.typing.ArrayLike) -> FlightState:
    """The next segment's start: where a flight ended, on a new hierarchy's (level, vertex).

    The shape and the actuator state carry over; the command is the located vertex, so the
    actuator first settles onto the vertex the shape belongs to and the agent then decides
    from it. A located finest-level pseudo-goal is already a success: the agent holds it.
    """
    level = jnp.asarray(level, jnp.int32)
    vertex = jnp.asarray(vertex, jnp.int32)
    at_goal = (level == ft.hierarchy.goal.shape[0] - 1) & ft.hierarchy.goal[level, vertex]
    return end._replace(level=level, vertex=vertex, cmd=ft.coords[level, vertex],
                        decisions=jnp.int32(0), done=at_goal, success=at_goal,
                        since=jnp.asarray(0.0, jnp.float64), travel=jnp.zeros_like(end.travel))


@aot.jit
def continue_states(ft: FlightTables, end: FlightState, level: jax.typing.ArrayLike,
                    vertex: jax.typing.ArrayLike) -> FlightState:
    """`continue_state` for a batch: end leaves [B, R, ...], level and vertex [B, R]."""
    f = jax.vmap(jax.vmap(continue_state, in_axes=(None, 0, 0, 0)), in_axes=(None, 0, 0, 0))
    return f(ft, end, level, vertex)


@aot.jit(static_argnames=("config",))
def fly_batch(ft: FlightTables, q: jax.Array, keys: jax.Array, state: FlightState,
              p: FlightParams, config: FlightConfig) -> tuple[FlightState, History]:
    """`fly` over seeds and runs: q [B, M, S, A], keys [B, R], state leaves [B, R, ...]."""
    per_run = jax.vmap(fly, in_axes=(None, None, 0, 0, None, None))
    return jax.vmap(per_run, in_axes=(None, 0, 0, 0, None, None))(ft, q, keys, state, p, config)


def locate_starts(levels: Sequence[Level], ft: FlightTables,
                  points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(level, vertex) a continuous shape belongs to (`crosslevel.locate`), promoted through goals.

    A located pseudo-goal of a non-final level hands off up at once (the composite rule), so
    a run never acts from a coarser level's goal.

    Args:
      points: float[K, N] shapes.

    Returns:
      (level int32[K], vertex int32[K]).
    """
    level, vertex = locate(levels, points)
    up = np.asarray(ft.hierarchy.up)
    goal = np.asarray(ft.hierarchy.goal)
    for _ in range(len(levels) - 1):
        promote = (level < len(levels) - 1) & goal[level, vertex]
        vertex = np.where(promote, up[level, vertex], vertex).astype(np.int32)
        level = np.where(promote, level + 1, level).astype(np.int32)
    return level, vertex


def check_flight(decision: str, actuator: str, n_records: int | None, record_every: int,
                 cl_interpolation: str = "linear", *, prefix: str = "") -> None:
    """Eager checks of the static flight settings, each named `prefix` + its name (a config's
    ``operational.``); `n_records` None: not known yet."""
    if decision not in DECISIONS:
        raise ConfigError(f"{prefix}decision must be one of {DECISIONS}, got {decision!r}")
    if cl_interpolation not in CL_INTERPOLATIONS:
        raise ConfigError(f"{prefix}cl_interpolation must be one of {CL_INTERPOLATIONS}, "
                          f"got {cl_interpolation!r}")
    if actuator not in dynamics.ACTUATORS:
        raise ConfigError(
            f"{prefix}actuator must be one of {dynamics.ACTUATORS}, got {actuator!r}")
    counts = [("n_records", n_records)] if n_records is not None else []
    for name, v in [*counts, (f"{prefix}record_every", record_every)]:
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ConfigError(f"{name} must be a positive integer, got {v!r}")


def stack_q(qs: Sequence[jax.typing.ArrayLike]) -> jax.Array:
    """Final Q of every level [seeds, S_j, A] -> [seeds, M, S_max, A] (padding 0)."""
    size = max(np.shape(q)[-2] for q in qs)
    return jnp.stack([jnp.pad(jnp.asarray(q), [(0, 0), (0, size - np.shape(q)[-2]), (0, 0)])
                      for q in qs], axis=1)


def start_states(ft: FlightTables, start0: LevelTables, keys: jax.Array, runs: int,
                 actuator: str) -> tuple[FlightState, jax.Array, jax.Array]:
    """Runs at rest on level-1 start vertices drawn as the Monte Carlo draws them.

    Args:
      start0: level 1's tables (its starts); keys: typed PRNG keys [B], one per seed.

    Returns:
      (state leaves [B, R, ...], step keys [B, R], n_start).
    """
    return _start_states(ft, start0, keys, runs, actuator)


@aot.jit(static_argnames=("runs", "actuator"))
def _start_states(ft: FlightTables, start0, keys, runs: int, actuator: str):
    num_seeds = keys.shape[0]
    vertex, step_keys, n_start = evaluate.run_streams(keys, runs, start0)
    state = jax.vmap(lambda v: initial_state(ft, actuator, 0, v))(vertex)
    state = jax.tree.map(lambda a: a.reshape(num_seeds, runs, *a.shape[1:]), state)
    return state, step_keys.reshape(num_seeds, runs), n_start

