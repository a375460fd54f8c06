"""Tests of the batched Q-learner: exact TD maths, known Q*, episode counting, seeds, reference."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.drivers import training
from multires_q.learning import learner, level_env, qlearning, streaming, td
from multires_q.learning.planning import optimal_q
from multires_q.testing.reference import train_reference, train_reference_streaming


def env_params_of(goal, max_steps, boundary_penalty=0.0):
    """EnvParams of a toy level (every field given: the defaults live in the config)."""
    return level_env.EnvParams(goal=goal, boundary_penalty=boundary_penalty, max_steps=max_steps)


def test_hand_computed_td_update():
    q = jnp.array([[1.0, 2.0], [3.0, 5.0]], jnp.float32)
    one = lambda x, dt=jnp.int32: jnp.array([x], dt)  # noqa: E731
    new = learner.td_update(q, one(0), one(1), one(0.5, jnp.float32), one(1), one(False, bool),
                            one(True, bool), 0.5, 0.9)
    # delta = 0.5 + 0.9 * max(3, 5) - 2 = 3.0; Q[0, 1] = 2 + 0.5 * 3 = 3.5
    np.testing.assert_array_equal(np.asarray(new), [[1.0, 3.5], [3.0, 5.0]])


@pytest.mark.parametrize(("q0", "exit_can_win"), [(0.0, True), (1e-7, False)])
def test_a_learned_exit_ties_with_untried_actions_only_from_a_zero_table(q0, exit_can_win):
    """Why agent.q_init defaults to 1e-7: the boundary step (reward 0, terminal) is learned as
    exactly the zero table's value, so random tie-breaking still picks it; from 1e-7 it is
    learned as 5e-8 and the greedy action is always one of the three untried ones."""
    q = jnp.full((3, 4), q0, jnp.float32)
    one = lambda x, dt=jnp.int32: jnp.array([x], dt)  # noqa: E731
    # Vertex 1 takes action 3 out of the region: reward 0, terminated, state stays.
    q = learner.td_update(q, one(1), one(3), one(0.0, jnp.float32), one(1), one(True, bool),
                          one(True, bool), 0.5, 0.9)
    assert float(q[1, 3]) == np.float32(q0) / 2  # q0 + 0.5 * (0 - q0)
    chosen = {int(learner.greedy_action(q[1], jnp.uint32(bits))) for bits in range(64)}
    assert (3 in chosen) is exit_can_win
    assert {0, 1, 2} <= chosen  # ties among the untried actions are still broken at random


def test_terminated_does_not_bootstrap_but_truncated_does():
    q = jnp.array([[0.0, 0.0], [4.0, 2.0]], jnp.float32)
    s, a, nxt = (jnp.zeros(1, jnp.int32),) * 2 + (jnp.ones(1, jnp.int32),)
    r = jnp.ones(1, jnp.float32)
    valid = jnp.ones(1, bool)
    terminal = learner.td_update(q, s, a, r, nxt, jnp.ones(1, bool), valid, 1.0, 0.5)
    truncated = learner.td_update(q, s, a, r, nxt, jnp.zeros(1, bool), valid, 1.0, 0.5)
    assert float(terminal[0, 0]) == 1.0  # r only
    assert float(truncated[0, 0]) == 1.0 + 0.5 * 4.0  # r + gamma max Q(s')


def test_duplicate_pairs_in_a_batch_move_q_by_the_mean_td_error():
    q = jnp.zeros((3, 2), jnp.float32)
    s = jnp.array([0, 0, 0, 2, 1], jnp.int32)
    a = jnp.array([1, 1, 1, 0, 0], jnp.int32)
    r = jnp.array([1.0, 2.0, 6.0, 4.0, 100.0], jnp.float32)
    term = jnp.ones(5, bool)
    valid = jnp.array([True, True, True, True, False])
    new = np.asarray(learner.td_update(q, s, a, r, s, term, valid, 0.5, 0.9))
    expected = np.zeros((3, 2), np.float32)
    expected[0, 1] = 0.5 * (1 + 2 + 6) / 3  # mean of the three deltas from the pre-update table
    expected[2, 0] = 0.5 * 4.0
    np.testing.assert_allclose(new, expected, rtol=1e-6)  # the invalid entry changed nothing


def test_argmax_ties_are_broken_at_random_not_by_action_order():
    q_s = jnp.array([1.0, 3.0, 3.0, 0.0], jnp.float32)
    tie_bits = jax.random.bits(jax.random.key(0), (4000,), jnp.uint32)
    actions = np.asarray(jax.vmap(learner.greedy_action, in_axes=(None, 0))(q_s, tie_bits))
    counts = np.bincount(actions, minlength=4)
    assert counts[0] == counts[3] == 0
    assert 1800 < counts[1] < 2200 and 1800 < counts[2] < 2200


def test_learner_converges_to_value_iteration_q_star_on_a_chain(toy):
    tables = toy.chain_level(6)
    env_params = env_params_of(0.6, 30)
    agent = qlearning.AgentParams(learning_rate=0.5, gamma=0.9, eps_start=1.0, eps_end=1.0)
    cfg = qlearning.LearnerConfig(num_envs=8, episodes=1200, record_every=400, q_dtype="float32")
    out = training.train_level([0], tables, env_params, agent, cfg)
    learned = np.asarray(out.q[0, -1])
    expected = optimal_q(tables, env_params, 0.9)
    non_goal = ~np.asarray(tables.goal)
    np.testing.assert_allclose(learned[non_goal], expected[non_goal], atol=1e-5)
    assert np.asarray(out.stats.finite).all()


@pytest.mark.parametrize("num_envs", [1, 7, 64])
def test_every_chunk_holds_exactly_record_every_completed_episodes(num_envs, paper_agent):
    # One-step episodes: every action from a start reaches a goal or leaves the domain,
    # so the steps of a chunk count its episodes independently of the learner's counters.
    neighbors = np.array([[1, -2], [1, 1], [-2, 1]], np.int32)
    tables = level_env.make_tables([0.0, 1.0, 0.5], [False, True, False], [True] * 3, neighbors)
    cfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=300, record_every=100,
                                  q_dtype="float32")
    env_params = env_params_of(1.0, 5)
    out = training.train_level([0, 1], tables, env_params, paper_agent, cfg)
    np.testing.assert_array_equal(out.stats.steps, 100)
    np.testing.assert_array_equal(out.stats.episodes, [[100, 200, 300]] * 2)
    np.testing.assert_array_equal(out.stats.iterations, -(-100 // min(num_envs, 100)))


@pytest.mark.parametrize("num_envs", [1, 7, 64])
def test_episode_count_is_exact_with_episodes_of_random_length(num_envs, toy, paper_agent):
    tables, _ = toy.box_level(6, 7, goal_row=4, goal_value=0.5)
    cfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=150, record_every=50,
                                  q_dtype="float32")
    env_params = env_params_of(0.5, 40)
    out = training.train_level([3], tables, env_params, paper_agent, cfg, per_call=2)
    np.testing.assert_array_equal(out.stats.episodes[0], [50, 100, 150])
    assert int(out.state.episodes[0]) == 150
    assert out.q.shape == (1, 3, 42, 4)
    # Every episode takes 1 to max_steps steps, so a chunk of 50 takes 50 to 50 x 40.
    assert np.all((50 <= out.stats.steps[0]) & (out.stats.steps[0] <= 50 * 40))
    if num_envs == 1:  # an independent count: the NumPy loop replays the same episodes
        ref = train_reference(tables, env_params, paper_agent, episodes=150, record_every=50,
                              key=jax.random.key(3))
        np.testing.assert_array_equal(out.stats.steps[0], ref.steps)
        assert int(out.state.env_steps[0]) == ref.env_steps


def _streaming_chunks(num_envs, episodes, record_every):
    """Hand model of the streaming rule for one-step episodes: (steps, iterations) per chunk.

    Every active environment completes one episode per batched step; a step belongs to
    the first chunk not yet complete, and ends every chunk whose last episode it completes.
    """
    steps, iterations = [0] * (episodes // record_every), [0] * (episodes // record_every)
    started, completed = min(num_envs, episodes), 0
    while completed < episodes:
        active = started - completed  # all in flight, each finishing this step
        chunk = completed // record_every
        steps[chunk] += active
        iterations[chunk] += 1
        completed += active
        started = min(completed + num_envs, episodes)
    return steps, iterations


@pytest.mark.parametrize(("num_envs", "per_call"), [(130, 9), (250, 1)])
def test_streaming_credits_episodes_in_step_then_environment_order(num_envs, per_call,
                                                                   paper_agent):
    # num_envs > record_every: episodes carry over snapshots and one step can end several
    # chunks (those chunks then take no step of their own); the level still ends with
    # exactly `episodes` completed and every environment idle. One-step episodes again.
    neighbors = np.array([[1, -2], [1, 1], [-2, 1]], np.int32)
    tables = level_env.make_tables([0.0, 1.0, 0.5], [False, True, False], [True] * 3, neighbors)
    cfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=450, record_every=50,
                                  q_dtype="float32")
    assert cfg.streaming and cfg.envs == num_envs
    out = training.train_level([0, 1], tables, env_params_of(1.0, 5), paper_agent, cfg,
                               per_call=per_call)
    steps, iterations = _streaming_chunks(num_envs, 450, 50)
    if num_envs == 130:  # the model itself, written out: 130 | 130 | 130 | 60 per step
        assert steps == [130, 0, 130, 0, 0, 130, 0, 60, 0]
    np.testing.assert_array_equal(out.stats.steps, [steps] * 2)
    np.testing.assert_array_equal(out.stats.iterations, [iterations] * 2)
    np.testing.assert_array_equal(out.stats.episodes, [list(range(50, 451, 50))] * 2)
    np.testing.assert_array_equal(out.state.episodes, 450)
    np.testing.assert_array_equal(out.state.env_steps, 450)
    assert not np.asarray(out.state.stream.active).any()
    # Success fractions are over exactly 50 credited episodes each.
    successes = np.asarray(out.stats.success_fraction) * 50
    np.testing.assert_allclose(successes, np.round(successes), atol=1e-4)


def test_streaming_matches_the_numpy_reference_step_for_step(toy, paper_agent):
    # Episodes of random length, 37 environments, snapshots every 10: the NumPy replay of
    # the documented rules gives the same steps per chunk, successes and tables. Seed 3
    # inside a batch equals seed 3 alone, and splitting the level into calls (episodes in
    # flight across them) changes nothing.
    tables, _ = toy.box_level(6, 7, goal_row=4, goal_value=0.5)
    env_params = env_params_of(0.5, 40)
    cfg = qlearning.LearnerConfig(num_envs=37, episodes=150, record_every=10, q_dtype="float32")
    out = training.train_level([3, 5], tables, env_params, paper_agent, cfg, per_call=4)
    alone = training.train_level([3], tables, env_params, paper_agent, cfg)
    for x, y in zip(jax.tree.leaves((out.q, out.stats)), jax.tree.leaves((alone.q, alone.stats)),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(x)[0], np.asarray(y)[0])
    ref = train_reference_streaming(tables, env_params, paper_agent, num_envs=37, episodes=150,
                                    record_every=10, key=jax.random.key(3))
    np.testing.assert_array_equal(np.asarray(out.stats.steps[0]), ref.steps)
    assert 0 in ref.steps  # some step completed two chunks' episodes: the repeat is covered
    np.testing.assert_allclose(np.asarray(out.stats.success_fraction[0]), ref.success_fraction,
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(out.stats.mean_return[0]), ref.mean_return, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.q[0]), ref.q, rtol=1e-6, atol=1e-7)
    assert np.abs(ref.q).max() > 0
    assert int(out.state.env_steps[0]) == ref.env_steps


def test_returns_of_compacted_slots_sum_as_over_every_environment_in_place():
    # XLA reassociates a float sum by position: the same values moved to the front of 512
    # slots sum to other bits (seed 1, checked), so `_return_sum` puts them back first.
    r = np.random.default_rng(1)
    full = np.where(r.random(4096) < 0.05,
                    r.normal(size=4096) * 10.0 ** r.integers(-4, 3, 4096), 0).astype(np.float32)
    where = np.flatnonzero(full)
    index = np.full(512, 4096, np.int32)  # 4096: an empty slot
    index[:len(where)] = where
    values = np.zeros(512, np.float32)
    values[:len(where)] = full[where]
    cfg = types.SimpleNamespace(envs=4096)
    total = jax.jit(lambda v, i: streaming._return_sum(v, types.SimpleNamespace(index=i), cfg))(
        jnp.asarray(values), jnp.asarray(index))
    assert total == jax.jit(jnp.sum)(jnp.asarray(full))
    assert jax.jit(jnp.sum)(jnp.asarray(values)) != total  # what it avoids


def _leaves(out):
    """Every leaf of a `train_level` result (the keys as their words)."""
    return jax.tree.leaves((out.q, out.stats, out.state._replace(
        key=jax.random.key_data(out.state.key))))


@pytest.mark.parametrize("algorithm", ["q_learning", "sarsa", "expected_sarsa", "double_q"])
def test_every_algorithm_streams_the_same_bits_in_fewer_slots_and_in_any_calls(
        algorithm, toy, paper_agent, monkeypatch):
    # The streaming regime (600 environments > record_every: episodes carry over snapshots)
    # of every algorithm. Each variant is another compiled program (compile time is most of
    # this test), so one level serves both comparisons:
    # - every leaf of the result, with and without the phases of fewer slots (two seeds that
    #   reach the last wave at different steps; the level split over calls);
    # - one call per chunk, every chunk started by `_begin_chunk`, gives the same numbers as
    #   calls in which each seed moves from chunk to chunk on its own (sarsa: a chunk's
    #   first actions come from the table at its start either way);
    # - q_learning: the NumPy replay of the same level, step for step.
    tables, _ = toy.box_level(6, 7, goal_row=4, goal_value=0.5)
    cfg = qlearning.LearnerConfig(num_envs=600, episodes=2400, record_every=100, q_dtype="float32",
                                  algorithm=algorithm)
    assert cfg.streaming and streaming.compaction_sizes(600) == (600, 75)

    def run(per_call):
        return training.train_level([2, 5], tables, env_params_of(0.5, 40), paper_agent, cfg,
                                    per_call=per_call)

    # The jitted learner reads compaction_sizes when it traces: the one-size run first, then
    # the real one (traced afresh and left in the caches, as any later caller would trace it).
    sizes = streaming.compaction_sizes
    monkeypatch.setattr(streaming, "compaction_sizes", lambda n: (n,))
    jax.clear_caches()
    one_size = run(12)
    monkeypatch.setattr(streaming, "compaction_sizes", sizes)
    jax.clear_caches()
    out = run(12)
    for x, y in zip(_leaves(out), _leaves(one_size), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))

    np.testing.assert_array_equal(out.stats.episodes, [list(range(100, 2401, 100))] * 2)
    np.testing.assert_array_equal(out.state.episodes, 2400)
    np.testing.assert_array_equal(np.asarray(out.stats.steps).sum(axis=1), out.state.env_steps)
    assert np.asarray(out.stats.finite).all() and np.abs(np.asarray(out.q)).max() > 0
    assert not np.asarray(out.state.stream.active).any()
    apart = run(1)
    for x, y in zip(jax.tree.leaves((out.q, out.stats)), jax.tree.leaves((apart.q, apart.stats)),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    if algorithm == "q_learning":
        # Once every episode has started and at most 75 environments are in one (or
        # completed one in the last step), the learner goes on in 75 slots. The NumPy
        # replay knows nothing of slots: same steps per chunk, returns and tables (seed 2).
        assert streaming.compaction_sizes(511) == (511,)
        ref = train_reference_streaming(tables, env_params_of(0.5, 40), paper_agent,
                                        num_envs=600, episodes=2400, record_every=100,
                                        key=jax.random.key(2))
        np.testing.assert_array_equal(np.asarray(out.stats.steps[0]), ref.steps)
        np.testing.assert_allclose(np.asarray(out.stats.mean_return[0]), ref.mean_return,
                                   atol=1e-6)
        np.testing.assert_allclose(np.asarray(out.q[0]), ref.q, rtol=1e-6, atol=1e-7)
        assert int(out.state.env_steps[0]) == ref.env_steps


@pytest.fixture(scope="module")
def small_level(toy):
    return toy.box_level(5, 6, goal_row=3, goal_value=0.5)[0]


def _small_run(tables, agent, seeds, num_envs=5):
    cfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=60, record_every=20,
                                  q_dtype="float32")
    out = training.train_level(seeds, tables, env_params_of(0.5, 25), agent, cfg)
    return out.state, (out.q, out.stats)


def test_same_seed_gives_identical_tables_and_curves(small_level, paper_agent):
    _, a = _small_run(small_level, paper_agent, [4])
    _, b = _small_run(small_level, paper_agent, [4])
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


def test_seed_inside_a_vmapped_batch_equals_a_single_run_bitwise(small_level, paper_agent):
    _, batch = _small_run(small_level, paper_agent, [3, 4, 9])
    _, single = _small_run(small_level, paper_agent, [4])
    for x, y in zip(jax.tree.leaves(batch), jax.tree.leaves(single), strict=True):
        np.testing.assert_array_equal(np.asarray(x)[1], np.asarray(y)[0])


def test_different_seeds_give_different_tables(small_level, paper_agent):
    _, (q, _) = _small_run(small_level, paper_agent, [0, 1])
    assert not np.array_equal(q[0], q[1])


@pytest.mark.parametrize(("penalty", "q0", "horizon", "goal_reward"),
                         [(-0.25, None, None, 0.0), (0.0, 1e-7, None, 0.0),
                          (0.0, 1e-7, 15, 0.0), (0.0, 1e-7, None, 1.0)])
def test_one_env_matches_the_numpy_reference_step_for_step(penalty, q0, horizon, goal_reward,
                                                           toy):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    env_params = level_env.EnvParams(goal=0.5, boundary_penalty=penalty, max_steps=12,
                                     goal_reward=goal_reward)
    agent = qlearning.AgentParams(learning_rate=0.5, gamma=0.9, eps_start=1.0, eps_end=0.05)
    cfg = qlearning.LearnerConfig(num_envs=1, episodes=40, record_every=10, q_dtype="float32",
                                  schedule_episodes=horizon)
    q_init = None if q0 is None else np.full(tables.neighbors.shape, q0, np.float32)
    out = training.train_level([11], tables, env_params, agent, cfg, q_init=q_init)
    ref = train_reference(tables, env_params, agent, episodes=40, record_every=10,
                          key=jax.random.key(11), q_init=q_init, schedule_episodes=horizon)
    # Same trajectories (step counts, successes) and the same tables up to float32 rounding:
    # XLA may fuse a multiply-add (one rounding) where NumPy rounds twice.
    np.testing.assert_array_equal(np.asarray(out.stats.steps[0]), ref.steps)
    np.testing.assert_allclose(np.asarray(out.q[0]), ref.q, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(out.stats.success_fraction[0]), ref.success_fraction)
    assert np.abs(ref.q).max() > 0  # it learned something, so the comparison is not vacuous


def test_numpy_reference_with_its_own_generator_learns_the_chain(toy):
    tables = toy.chain_level(5)
    env_params = env_params_of(0.5, 20)
    agent = qlearning.AgentParams(learning_rate=0.5, gamma=0.9, eps_start=1.0, eps_end=1.0)
    ref = train_reference(tables, env_params, agent, episodes=600, record_every=300, seed=0)
    non_goal = ~np.asarray(tables.goal)
    np.testing.assert_allclose(ref.q[-1][non_goal], optimal_q(tables, env_params, 0.9)[non_goal],
                               atol=1e-5)


def test_non_finite_q_is_flagged_and_train_level_raises(toy, paper_agent):
    tables = toy.chain_level(4)
    q_init = np.zeros((4, 2), np.float32)
    q_init[0, 0] = np.nan
    cfg = qlearning.LearnerConfig(num_envs=2, episodes=10, record_every=10, q_dtype="float32")
    state = qlearning.init_learner([0], tables, env_params_of(0.5, 10), cfg, q_init)
    _, out = qlearning.train_chunks(state, tables, env_params_of(0.5, 10), paper_agent, cfg, 1)
    assert not bool(out.stats.finite[0, 0])
    with pytest.raises(FloatingPointError):
        training.train_level([0], tables, env_params_of(0.5, 10), paper_agent, cfg, q_init=q_init)


def test_train_chunks_compiles_once_per_level_shape(toy, paper_agent):
    tables, _ = toy.box_level(4, 5, goal_row=2, goal_value=0.5)
    cfg = qlearning.LearnerConfig(num_envs=3, episodes=20, record_every=10, q_dtype="float32")
    env_params = env_params_of(0.5, 10)
    state = qlearning.init_learner([0, 1], tables, env_params, cfg)
    state, _ = qlearning.train_chunks(state, tables, env_params, paper_agent, cfg, 1)
    before = qlearning.train_chunks._cache_size()
    # Same shapes, other contents and parameters.
    other, _ = toy.box_level(4, 5, goal_row=3, goal_value=0.5)
    qlearning.train_chunks(state, other, env_params._replace(goal=0.7),
                           paper_agent._replace(gamma=0.8),
                           cfg, 1)
    assert qlearning.train_chunks._cache_size() == before


def test_epsilon_anneals_over_the_schedule_horizon_then_stays_at_its_end():
    cfg = qlearning.LearnerConfig(num_envs=1, episodes=15000, record_every=200, q_dtype="float32",
                                  schedule_episodes=5000)
    assert cfg.horizon == 5000 and cfg.num_chunks == 75
    assert qlearning.LearnerConfig(1, 15000, 200, "float32").horizon == 15000
    with pytest.raises(ConfigError, match="schedule_episodes"):
        qlearning.LearnerConfig(1, 200, 200, "float32", schedule_episodes=0)


def test_epsilon_anneals_linearly_over_the_level_episodes(paper_agent):
    params = paper_agent
    eps = [float(learner.epsilon_at(params, jnp.int32(e), 5000)) for e in (0, 2500, 5000, 9000)]
    np.testing.assert_allclose(eps, [1.0, 0.525, 0.05, 0.05], rtol=1e-6)
    assert float(learner.learning_rate_at(params, jnp.int32(4000), 5000)) == 0.5


def test_init_from_coarser_gathers_nearest_coarse_rows():
    q_coarse = jnp.arange(2 * 3 * 2, dtype=jnp.float32).reshape(2, 3, 2)  # [seeds, S_c, A]
    fine = qlearning.init_from_coarser(q_coarse, np.array([2, 2, 0, 1]))
    assert fine.shape == (2, 4, 2)
    np.testing.assert_array_equal(fine[1, 0], q_coarse[1, 2])
    np.testing.assert_array_equal(fine[0, 2], q_coarse[0, 0])


def test_bad_settings_are_rejected_eagerly(toy):
    with pytest.raises(ConfigError, match="record_every"):
        qlearning.LearnerConfig(num_envs=1, episodes=5000, record_every=300, q_dtype="float32")
    with pytest.raises(ConfigError, match="num_envs"):
        qlearning.LearnerConfig(num_envs=0, episodes=200, record_every=200, q_dtype="float32")
    tables = toy.chain_level(4)
    with pytest.raises(ConfigError, match="q_init"):
        qlearning.init_learner([0], tables, env_params_of(0.5, 10),
                               qlearning.LearnerConfig(num_envs=1, episodes=200, record_every=200,
                                                       q_dtype="float32"), np.zeros((3, 2)))


def test_padding_a_level_changes_no_learning_result(toy, paper_agent):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    cfg = qlearning.LearnerConfig(num_envs=4, episodes=40, record_every=20, q_dtype="float32")
    env_params = env_params_of(0.5, 20)
    plain = training.train_level([2], tables, env_params, paper_agent, cfg)
    padded = training.train_level([2], level_env.pad_tables(tables, 50), env_params, paper_agent,
                                  cfg)
    np.testing.assert_array_equal(padded.q[..., :30, :], plain.q)
    np.testing.assert_array_equal(padded.q[..., 30:, :], 0.0)
    np.testing.assert_array_equal(padded.stats.steps, plain.stats.steps)


def test_all_tied_actions_are_chosen_uniformly():
    tie_bits = jax.random.bits(jax.random.key(1), (4000,), jnp.uint32)
    actions = np.asarray(jax.vmap(learner.greedy_action, in_axes=(None, 0))(jnp.zeros(4), tie_bits))
    assert np.all(np.abs(np.bincount(actions, minlength=4) - 1000) < 120)


@pytest.mark.parametrize("batch", [9, 300])  # all-pairs and sort-based duplicate counting
def test_duplicate_averaging_matches_a_numpy_group_mean(batch):
    rng = np.random.default_rng(batch)
    s = rng.integers(0, 4, batch).astype(np.int32)
    a = rng.integers(0, 2, batch).astype(np.int32)
    r = rng.normal(size=batch).astype(np.float32)
    valid = rng.random(batch) < 0.8
    new = learner.td_update(jnp.zeros((4, 2), jnp.float32), jnp.asarray(s), jnp.asarray(a),
                            jnp.asarray(r), jnp.asarray(s), jnp.ones(batch, bool),
                            jnp.asarray(valid), 0.5, 0.9)
    expected = np.zeros((4, 2))
    for i in range(4):
        for j in range(2):
            pick = valid & (s == i) & (a == j)
            expected[i, j] = 0.5 * r[pick].mean() if pick.any() else 0.0
    np.testing.assert_allclose(np.asarray(new), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("num_actions", [2, 4, 6])
def test_greedy_action_is_the_tie_bits_mod_k_th_of_the_tied_actions(num_actions):
    rng = np.random.default_rng(num_actions)
    rows = rng.integers(0, 3, (2000, num_actions)).astype(np.float32)  # many ties
    rows[::50] = np.nan  # a diverged row: no maximum, action 0 (as reference._choose)
    tie_bits = rng.integers(0, 2**32, 2000, dtype=np.uint64).astype(np.uint32)
    expected = []
    for row, bits in zip(rows, tie_bits, strict=True):
        tied = np.flatnonzero(row == row.max())
        expected.append(tied[bits % len(tied)] if len(tied) else 0)
    per_row = jax.jit(jax.vmap(learner.greedy_action))(rows, tie_bits)
    broadcast = jax.jit(learner.greedy_action)(rows, tie_bits)  # rows [K, A] at once
    np.testing.assert_array_equal(np.asarray(per_row), expected)
    np.testing.assert_array_equal(np.asarray(broadcast), expected)
    np.testing.assert_array_equal(np.asarray(jax.jit(td.row_max)(rows)), rows.max(axis=1))
