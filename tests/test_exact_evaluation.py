"""The Monte Carlo evaluator against exact absorbing-Markov-chain probabilities.

Under a fixed Q table without argmax ties an evaluation run is a finite Markov chain: at
every step the action is the greedy one with probability 1 - eps and a uniformly random
one of all A actions with probability eps. The success probability of one run, with the
finite step cap, is therefore an exact number: the chance, summed over steps 1..cap, of
being absorbed in "success" at that step, computed here by propagating the distribution
over the transient states in NumPy. The chain is built from the rules in the module
docstrings of `learning.evaluate` and `learning.composite` (and the paper's Sec. VI-B),
written out again below independently of the package: only the level definitions
(neighbour tables, goals, maps) are shared. A Monte Carlo rate from `N` runs then lies
within a few binomial standard errors sqrt(p (1 - p) / N) of the exact p, while the exact
probabilities of the wrong conventions (random action over the other A - 1 actions only, no
random actions, a different hand-off rule) lie far outside that interval.
"""

import math

import jax
import numpy as np

from multires_q.discretization.grid import LEAVES_DOMAIN, LEAVES_REGION
from multires_q.learning import composite, evaluate, level_env

Z = 4.5  # half-width of the acceptance interval, in binomial standard errors


def box(xs, ys, x_exit=LEAVES_DOMAIN, y_exit=LEAVES_DOMAIN):
    """A 2-D box of vertices at coordinates xs x ys; actions +x, -x, +y, -y (A = 4).

    Returns (points float[S, 2], neighbours int32[S, 4]); a step out of the box along x
    gives `x_exit`, along y `y_exit`.
    """
    nx, ny = len(xs), len(ys)
    ij = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2)
    nb = np.empty((nx * ny, 4), np.int32)
    for axis, (n, code) in enumerate(((nx, x_exit), (ny, y_exit))):
        for k, sign in enumerate((1, -1)):
            t = ij.copy()
            t[:, axis] += sign
            inside = (t[:, axis] >= 0) & (t[:, axis] < n)
            nb[:, 2 * axis + k] = np.where(inside, t[:, 0] * ny + t[:, 1], code)
    points = np.stack([np.asarray(xs, float)[ij[:, 0]], np.asarray(ys, float)[ij[:, 1]]], -1)
    return points, nb


def q_for(greedy, num_actions):
    """A Q table whose row s has its unique maximum at `greedy[s]` (no ties anywhere)."""
    s = len(greedy)
    q = -np.tile(np.arange(1, num_actions + 1, dtype=np.float32), (s, 1))  # distinct, < 0
    q[np.arange(s), greedy] = 1.0
    return q


def action_probs(greedy, num_actions, eps, others_only=False):
    """P(action a at vertex s) [S, A]: greedy w.p. 1 - eps, else uniform random action.

    The random action is uniform over all A actions (the greedy one included, so the
    greedy action has total probability 1 - eps + eps / A) or, with `others_only`, over
    the A - 1 non-greedy actions only (greedy probability exactly 1 - eps).
    """
    s = len(greedy)
    onehot = np.zeros((s, num_actions))
    onehot[np.arange(s), greedy] = 1.0
    if others_only:
        return (1.0 - eps) * onehot + eps * (1.0 - onehot) / (num_actions - 1)
    return (1.0 - eps) * onehot + eps / num_actions


def binomial_interval(p, runs):
    """p -+ Z binomial standard errors of a Monte Carlo mean of `runs` runs."""
    half = Z * math.sqrt(max(p * (1.0 - p), 1e-12) / runs)
    return p - half, p + half


# ----------------------------------------------------------------------------- one level


def exact_single_level(neighbors, goal, region, greedy, eps, cap, others_only=False):
    """Exact success probability of one evaluation run on one level (finite horizon).

    Transient states: the non-goal vertices. Start: uniform over region & ~goal. A step to
    a pseudo-goal absorbs in success, a step to -1 or -2 in failure; after `cap` steps the
    run has failed. Returns the probability of success within `cap` steps.
    """
    neighbors = np.asarray(neighbors)
    goal = np.asarray(goal, bool)
    s, a = neighbors.shape
    probs = action_probs(greedy, a, eps, others_only)
    move = np.zeros((s, s))  # transient -> transient
    win = np.zeros(s)  # transient -> success in one step
    for v in range(s):
        for act in range(a):
            target = neighbors[v, act]
            if target < 0:
                continue  # failure: the mass leaves the chain
            if goal[target]:
                win[v] += probs[v, act]
            else:
                move[v, target] += probs[v, act]
    start = np.asarray(region, bool) & ~goal
    dist = start / start.sum()
    success = 0.0
    for _ in range(cap):
        success += dist @ win
        dist = dist @ move
    return success


CORRIDOR = 25  # vertices along x of a one-vertex-wide corridor
CORRIDOR_GOAL = 16  # the pseudo-goal (both ends and every y step leave the domain)


def test_single_level_success_with_5_percent_random_actions_matches_the_exact_chain():
    """One level, fixed greedy policy, eps = 0.05: Monte Carlo rate == exact chain probability.

    The level is a corridor of 25 vertices (x = 0..24, a single y) with the pseudo-goal at
    x = 16; every +-y step and the steps off either end leave the domain (-2). The greedy
    action points along x toward the goal, so without random actions every run succeeds
    (exactly 1). With eps = 0.05 each step is greedy w.p. 1 - eps + eps/4 = 0.9625, goes
    back w.p. 0.0125 and fails (+-y) w.p. 0.025; the step cap (16 = the farthest start's
    distance) also ends runs that stepped back. The exact probability of this finite
    chain is computed by propagating the start distribution for `max_steps` steps (a cap
    of one step fewer gives a value outside the interval, so the cap is pinned too). The
    "random action among the other 3 only" convention (greedy w.p. exactly 0.95) gives a
    clearly different exact number, outside the interval of the Monte Carlo rate.
    """
    points, nb = box(np.arange(CORRIDOR), [0.0])
    x = points[:, 0]
    goal = x == CORRIDOR_GOAL
    region = np.ones(CORRIDOR, bool)
    greedy = np.where(x < CORRIDOR_GOAL, 0, 1)  # +x left of the goal, -x right of it
    tables = level_env.make_tables(x, goal, region, nb)
    q = q_for(greedy, 4)
    cap = int(max(CORRIDOR_GOAL, CORRIDOR - 1 - CORRIDOR_GOAL))  # the farthest start's distance
    params = level_env.EnvParams(goal=float(CORRIDOR_GOAL), boundary_penalty=0.0, max_steps=cap)
    eps, runs = 0.05, 40_000

    exact = exact_single_level(nb, goal, region, greedy, eps, cap)
    others = exact_single_level(nb, goal, region, greedy, eps, cap, others_only=True)
    no_random = exact_single_level(nb, goal, region, greedy, 0.0, cap)
    lo, hi = binomial_interval(exact, runs)
    assert abs(no_random - 1.0) < 1e-12  # every start reaches the goal within the cap
    assert hi < no_random  # the random actions matter ...
    assert not lo <= others <= hi  # ... and so does over which actions they are drawn
    # The cap counts steps: a run may still succeed on its `max_steps`-th step.
    assert not lo <= exact_single_level(nb, goal, region, greedy, eps, cap - 1) <= hi

    rate = float(evaluate.success_rate(jax.random.key(11), tables, q, params, runs=runs,
                                       random_action_prob=eps))
    assert lo <= rate <= hi, (rate, exact, (lo, hi), others)

    deterministic = evaluate.success_rate(jax.random.key(12), tables, q, params, runs=2_000,
                                          random_action_prob=0.0)
    assert float(deterministic) == 1.0


# ----------------------------------------------------------------------------- composite


def exact_composite(neighbors, goals, greedy, up, down, eps, cap, handoff="descend"):
    """Exact success probability of one composite-agent run (product space (level, vertex)).

    Rules (module docstring of `multires_q.learning.composite`): start uniform over the non-goal
    vertices of level 0; act with level j's policy; after a step to vertex v on level j,
    while v is a pseudo-goal of a level j < M-1, move to (j + 1, up[j][v]); on a pseudo-goal
    of the finest level the run has succeeded. A -2 step is failure, so is -1 on level 0.
    A -1 step on level j > 0 (`handoff`):
      "descend": go to (j - 1, down[j][v]) of the current vertex v, then promote as above;
      "fail": (wrong rule) failure;
      "stay": (wrong rule) stay at (j, v);
      "no_promote": (wrong rule) go to (j - 1, down[j][v]) but do not promote there.
    After `cap` steps without success the run has failed.

    Args:
      neighbors, goals, greedy: per level int[S_j, A], bool[S_j], int[S_j].
      up: M-1 maps int[S_j] (level j -> j+1); down: M maps, down[j] int[S_j] (j -> j-1).
    """
    num_levels = len(neighbors)
    offset = np.cumsum([0] + [len(g) for g in goals])
    total = int(offset[-1])
    success_state, failure_state = total, total + 1  # absorbing

    def index(level, v):
        return int(offset[level] + v)

    def promoted(level, v):
        while level < num_levels - 1 and goals[level][v]:
            level, v = level + 1, int(up[level][v])
        return success_state if goals[level][v] else index(level, v)

    step = np.zeros((total + 2, total + 2))
    step[success_state, success_state] = step[failure_state, failure_state] = 1.0
    for level in range(num_levels):
        nb = np.asarray(neighbors[level])
        probs = action_probs(greedy[level], nb.shape[1], eps)
        for v in range(nb.shape[0]):
            for act in range(nb.shape[1]):
                target = nb[v, act]
                if target >= 0:
                    to = promoted(level, target)
                elif target == LEAVES_DOMAIN or level == 0 or handoff == "fail":
                    to = failure_state
                elif handoff == "stay":
                    to = index(level, v)
                elif handoff == "no_promote":
                    to = index(level - 1, int(down[level][v]))
                else:
                    to = promoted(level - 1, int(down[level][v]))
                step[index(level, v), to] += probs[v, act]
    dist = np.zeros(total + 2)
    starts = np.flatnonzero(~np.asarray(goals[0], bool))
    dist[offset[0] + starts] = 1.0 / len(starts)
    for _ in range(cap):
        dist = dist @ step
    return dist[success_state]


def nearest(points, targets):
    """Index into `points` of each of `targets` (which must be among the points)."""
    hits = np.all(np.isclose(points[None, :, :], targets[:, None, :]), axis=-1)
    assert np.all(hits.sum(axis=1) == 1)
    return np.argmax(hits, axis=1).astype(np.int32)


def test_composite_hand_offs_with_random_actions_match_the_exact_absorbing_chain():
    """Two levels, eps = 0.3: composite Monte Carlo rate == exact product-chain probability.

    Level 0: 5 x 5 vertices at x, y = 0..4 (spacing 1), the whole domain (edges: -2),
    pseudo-goals on the row y = 2. Level 1: spacing 0.5 on the box x in [0, 4], y in [2, 3]
    (27 vertices); a step out of it along y leaves the region (-1), along x the domain (-2);
    pseudo-goals only at y = 2.5, x <= 2. up: a coarse goal -> the same point on level 1;
    down: a fine vertex -> its nearest coarse vertex (halves rounded up).
    Fixed greedy policies: level 0 goes -x while x > 2, then along y toward y = 2 (on the
    goal row, never acted on under the right rules, +x); level 1 always +y, so entering at
    (x, 2) with x <= 2 it succeeds in one step, but from x > 2 it leaves the fine box at
    y = 3 (-1) and must be handed back to level 0 at (x, 3) to get to x <= 2. With eps = 0
    every run succeeds; with eps = 0.3 (a random action of all 4, greedy included) the agent
    also drops out at the bottom of the box onto a coarse goal (immediate re-promotion,
    possibly at a snapped vertex) and wanders across levels. The run is a Markov chain on
    (level, vertex), its success probability within the cap 8 + 8 is exact, and three
    wrong hand-off rules (-1 = failure; stay on the fine vertex; descend without the
    re-promotion) give exact values outside the interval of the Monte Carlo rate.
    """
    p0, nb0 = box(np.arange(5.0), np.arange(5.0))
    p1, nb1 = box(np.arange(0.0, 4.01, 0.5), np.arange(2.0, 3.01, 0.5), y_exit=LEAVES_REGION)
    (x0, y0), (x1, y1) = p0.T, p1.T
    goal0, goal1 = y0 == 2, (y1 == 2.5) & (x1 <= 2)
    greedy0 = np.where(x0 > 2, 1, np.where(y0 < 2, 2, 3))  # -x, else +y / -y toward y = 2
    greedy0[goal0] = 0  # +x on the goal row: only the no-re-promotion rule ever acts there
    greedy1 = np.full(len(p1), 2)  # +y everywhere
    up0 = np.full(len(p0), -1, np.int32)
    up0[goal0] = nearest(p1, p0[goal0])
    down1 = nearest(p0, np.floor(p1 + 0.5))
    levels = [level_env.make_tables(y0, goal0, np.ones(len(p0), bool), nb0),
              level_env.make_tables(y1, goal1, np.ones(len(p1), bool), nb1)]
    qs = [q_for(greedy0, 4), q_for(greedy1, 4)]
    params = [level_env.EnvParams(goal=2.5, boundary_penalty=0.0, max_steps=8)] * 2
    cap = 16  # the sum of the per-level caps
    eps, runs = 0.3, 50_000

    def exact(handoff, eps=eps):
        return exact_composite([nb0, nb1], [goal0, goal1], [greedy0, greedy1], [up0],
                               [None, down1], eps, cap, handoff)

    p = exact("descend")
    lo, hi = binomial_interval(p, runs)
    assert abs(exact("descend", eps=0.0) - 1.0) < 1e-12
    for wrong in ("fail", "stay", "no_promote"):
        assert not lo <= exact(wrong) <= hi, wrong

    rate = float(composite.composite_success(jax.random.key(21), levels, qs, [up0], [down1], params,
                                             runs=runs, random_action_prob=eps))
    assert lo <= rate <= hi, (rate, p, (lo, hi), {w: exact(w) for w in ("fail", "stay",
                                                                        "no_promote")})

    greedy_only = composite.composite_success(jax.random.key(22), levels, qs, [up0], [down1],
                                              params, runs=2_000, random_action_prob=0.0)
    assert float(greedy_only) == 1.0
