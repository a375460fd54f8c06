"""The four TD targets against hand values, and the learners they drive in the one kernel."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from multires_q.core.errors import ConfigError
from multires_q.drivers import training
from multires_q.learning import learner, level_env, qlearning, td
from multires_q.settings import schema, validation
from multires_q.testing.reference import train_reference

ROW = jnp.array([1.0, 4.0, 2.0, 4.0], jnp.float32)  # Q(s', .): two tied maxima
OTHER = jnp.array([10.0, 20.0, 30.0, 40.0], jnp.float32)
R, GAMMA = jnp.float32(0.5), 0.5
NO, YES = jnp.asarray(False), jnp.asarray(True)


def test_q_learning_target_bootstraps_on_the_max_unless_terminated():
    assert float(td.target(R, td.q_learning_value(ROW), NO, GAMMA)) == 0.5 + 0.5 * 4.0
    assert float(td.target(R, td.q_learning_value(ROW), YES, GAMMA)) == 0.5


def test_sarsa_target_bootstraps_on_the_next_action():
    assert float(td.target(R, td.sarsa_value(ROW, jnp.int32(2)), NO, GAMMA)) == 0.5 + 0.5 * 2.0
    assert float(td.target(R, td.sarsa_value(ROW, jnp.int32(0)), NO, GAMMA)) == 0.5 + 0.5 * 1.0
    assert float(td.target(R, td.sarsa_value(ROW, jnp.int32(2)), YES, GAMMA)) == 0.5


def test_expected_sarsa_target_is_the_epsilon_greedy_expectation():
    # eps = 0.2, A = 4: the greedy share 0.8 goes to the tied maxima (both 4), and each action
    # gets 0.05 of the random share: 0.8 * 4 + 0.05 * (1 + 4 + 2 + 4) = 3.75.
    value = td.expected_sarsa_value(ROW, 0.2)
    np.testing.assert_allclose(float(value), 3.75, rtol=1e-6)
    np.testing.assert_allclose(float(td.target(R, value, NO, GAMMA)), 0.5 + 0.5 * 3.75, rtol=1e-6)
    assert float(td.target(R, value, YES, GAMMA)) == 0.5
    assert float(td.expected_sarsa_value(ROW, 1.0)) == 11.0 / 4  # uniform policy: the mean


def test_double_q_target_picks_with_its_own_table_and_values_with_the_other():
    own = jnp.array([0.0, 3.0, 5.0, 1.0], jnp.float32)
    assert float(td.target(R, td.double_q_value(own, OTHER), NO, GAMMA)) == 0.5 + 0.5 * 30.0
    # ties in the own table: the lowest index (ROW's maxima are actions 1 and 3)
    assert float(td.double_q_value(ROW, OTHER)) == 20.0
    assert float(td.target(R, td.double_q_value(own, OTHER), YES, GAMMA)) == 0.5


def test_truncation_at_the_step_cap_bootstraps_in_the_kernel():
    """A truncated step is not terminated: every target bootstraps through it (env.step_to)."""
    tables = level_env.make_tables(np.array([0.0, 0.5, 1.0]), np.array([False, False, True]),
                                   np.ones(3, bool), np.array([[1, -2], [2, 0], [2, 1]], np.int32))
    _, tr = level_env.step_to(tables, level_env.EnvState(jnp.int32(0), jnp.int32(0)), jnp.int32(0),
                              level_env.EnvParams(goal=1.0, boundary_penalty=0.0, max_steps=1),
                              level_env.EnvState(jnp.int32(1), jnp.int32(0)))
    assert bool(tr.truncated) and not bool(tr.terminated)
    q_next = jnp.array([3.0, 1.0], jnp.float32)
    for value in (td.q_learning_value(q_next), td.sarsa_value(q_next, jnp.int32(1)),
                  td.expected_sarsa_value(q_next, 0.5), td.double_q_value(q_next, q_next)):
        assert float(td.target(tr.reward, value, tr.terminated, 0.9)) == pytest.approx(
            0.5 + 0.9 * float(value))


def _run(algorithm, tables, eps, num_envs=1, seeds=(3,), episodes=40, max_steps=12):
    params = level_env.EnvParams(goal=0.5, boundary_penalty=0.0, max_steps=max_steps)
    agent = qlearning.AgentParams(learning_rate=0.5, gamma=0.9, eps_start=eps[0], eps_end=eps[1])
    cfg = qlearning.LearnerConfig(num_envs=num_envs, episodes=episodes, record_every=10,
                                  q_dtype="float32", algorithm=algorithm)
    q_init = np.full(tables.neighbors.shape, 1e-7, np.float32)
    return training.train_level(list(seeds), tables, params, agent, cfg, q_init=q_init)


@pytest.mark.parametrize("num_envs", [1, 8])  # 8: the batched scatter of duplicate pairs
def test_expected_sarsa_with_epsilon_zero_is_q_learning_bit_for_bit(num_envs, toy):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    a = _run("q_learning", tables, (0.0, 0.0), num_envs)
    b = _run("expected_sarsa", tables, (0.0, 0.0), num_envs)
    assert np.asarray(a.q).tobytes() == np.asarray(b.q).tobytes()
    c = _run("expected_sarsa", tables, (1.0, 0.05), num_envs)  # and not with exploration
    assert not np.array_equal(np.asarray(a.q), np.asarray(c.q))


@pytest.mark.parametrize("algorithm", td.ALGORITHMS)
def test_every_learner_matches_the_numpy_reference_step_for_step(algorithm, toy):
    """The kernel's rules (sarsa's one-step-ahead action, double_q's coin) replayed in NumPy;
    a step cap of 3 on a 6-row box truncates many of the exploring episodes."""
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    for max_steps in (3, 12):
        params = level_env.EnvParams(goal=0.5, boundary_penalty=-0.25, max_steps=max_steps)
        agent = qlearning.AgentParams(learning_rate=0.5, gamma=0.9, eps_start=1.0, eps_end=0.05)
        cfg = qlearning.LearnerConfig(num_envs=1, episodes=40, record_every=10, q_dtype="float32",
                                      algorithm=algorithm)
        q_init = np.full(tables.neighbors.shape, 1e-7, np.float32)
        out = training.train_level([11], tables, params, agent, cfg, q_init=q_init)
        ref = train_reference(tables, params, agent, episodes=40, record_every=10,
                              key=jax.random.key(11), q_init=q_init, algorithm=algorithm)
        np.testing.assert_array_equal(np.asarray(out.stats.steps[0]), ref.steps)
        np.testing.assert_allclose(np.asarray(out.q[0]), ref.q, rtol=1e-6, atol=1e-7)
        assert np.abs(ref.q).max() > 1e-3
        if algorithm != "q_learning":  # and it is not Q-learning under another name
            base = train_reference(tables, params, agent, episodes=40, record_every=10,
                                   key=jax.random.key(11), q_init=q_init)
            assert not np.array_equal(base.q, ref.q)


@pytest.mark.slow  # three compiles of the 8-environment kernel
@pytest.mark.parametrize("algorithm", ["sarsa", "expected_sarsa", "double_q"])
def test_learners_count_whole_episodes_with_parallel_environments(algorithm, toy):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    run = _run(algorithm, tables, (1.0, 0.05), num_envs=8, seeds=(3, 4), max_steps=5)
    np.testing.assert_array_equal(np.asarray(run.stats.episodes), [[10, 20, 30, 40]] * 2)
    assert int(np.asarray(run.stats.steps).sum()) == int(np.asarray(run.state.env_steps).sum())
    assert not np.array_equal(np.asarray(run.q[0]), np.asarray(run.q[1]))


def test_double_q_final_table_is_the_mean_of_its_two_tables(toy):
    tables, _ = toy.box_level(5, 6, goal_row=3, goal_value=0.5)
    run = _run("double_q", tables, (1.0, 0.05))
    qa, qb = np.asarray(run.state.q), np.asarray(run.state.q_b)
    assert not np.array_equal(qa, qb)  # each transition updates one of them
    np.testing.assert_array_equal(np.asarray(qlearning.policy_q(run.state)),
                                  (qa + qb) * np.float32(0.5))
    np.testing.assert_array_equal(np.asarray(run.q[:, -1]), (qa + qb) * np.float32(0.5))


def test_unknown_algorithm_is_a_config_error_naming_the_setting_and_value():
    cfg = schema.Config()
    cfg.agent.algorithm = "sarsa_lambda"
    with pytest.raises(ConfigError, match=r"agent\.algorithm .*'sarsa_lambda'"):
        validation.validate(cfg)
    with pytest.raises(ConfigError, match="algorithm"):
        qlearning.LearnerConfig(num_envs=1, episodes=10, record_every=10, q_dtype="float32",
                                algorithm="dqn")


@pytest.mark.parametrize("hold", [-1, 5000, 1.5])
def test_bad_eps_hold_is_a_config_error(hold):
    cfg = schema.Config()
    cfg.agent.eps_hold_episodes = hold
    with pytest.raises(ConfigError, match="agent.eps_hold_episodes"):
        validation.validate(cfg)


def test_eps_hold_reaches_eps_end_that_many_episodes_early():
    from multires_q.settings import adapter

    cfg = schema.Config()
    cfg.agent.eps_hold_episodes = 1000
    s = adapter.learner_settings(cfg)
    assert s.config.horizon == 4000 and s.config.episodes == 5000
    assert float(learner.epsilon_at(s.agent, 4000, s.config.horizon)) == np.float32(0.05)
    assert float(learner.epsilon_at(s.agent, 3999, s.config.horizon)) > 0.05
    assert adapter.learner_settings(cfg, baseline=True).config.horizon == 5000  # levels only
    assert adapter.learner_settings(schema.Config()).config.schedule_episodes is None  # default
