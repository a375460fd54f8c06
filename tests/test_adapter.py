"""Tests of the one adapter from the config to the learner, the environment and the levels."""

import pytest

from multires_q.discretization.grid import GridLevel
from multires_q.learning import learner
from multires_q.settings import adapter, schema


def test_the_baseline_is_the_same_learner_as_a_level_by_default():
    """Same parallel episodes and the same epsilon schedule (1 -> 0.05 over a level's 5,000
    episodes); only its episode budget differs (M x 5,000 = 15,000)."""
    cfg = schema.Config()
    level = adapter.learner_settings(cfg)
    base = adapter.learner_settings(cfg, baseline=True)
    assert base.agent == level.agent
    assert (base.config.num_envs, level.config.num_envs) == (1, 1)
    assert (base.config.episodes, level.config.episodes) == (15000, 5000)
    assert base.config.horizon == level.config.horizon == 5000
    for done, eps in ((0, 1.0), (2500, 0.525), (5000, 0.05), (12000, 0.05)):
        assert float(learner.epsilon_at(base.agent, done, base.config.horizon)) == \
            pytest.approx(eps, rel=1e-6)


def test_the_fast_baseline_of_earlier_runs_is_an_override_away():
    cfg = schema.Config()
    cfg.baseline.num_envs, cfg.baseline.eps_decay_episodes = 64, 15000
    fast = adapter.learner_settings(cfg, baseline=True).config
    assert (fast.num_envs, fast.episodes, fast.horizon, fast.schedule_episodes) == (
        64, 15000, 15000, None)


def test_env_params_take_the_goal_penalty_and_step_cap_from_the_config():
    cfg = schema.Config()
    cfg.env.boundary_penalty = -0.01
    p = adapter.env_params(GridLevel((10.0, 0.0), (18.0, 5.0), 0.5), cfg)
    assert (p.goal, p.boundary_penalty, p.max_steps) == (0.2, -0.01, 78)  # 3 x (16 + 10)


def test_the_seeds_of_a_job_start_at_its_seed():
    cfg = schema.Config()
    cfg.seed, cfg.num_seeds = 7, 3
    assert adapter.seeds(cfg) == [7, 8, 9]
