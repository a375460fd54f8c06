"""The DQN baseline: its Monte Carlo test on known policies, its schedule, its errors, a run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import (
    assert_near_exact,
    chain_level,
    continuous_chain,
    trained_two_seeds_alone_and_batched,
)

from multires_q.agents import dqn
from multires_q.core.errors import ConfigError
from multires_q.learning import bounds, evaluate
from multires_q.settings import schema, validation

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def chain():
    return continuous_chain()


def fixed_policy(action: int, num_actions: int = 2):
    """Network parameters whose greedy action is always `action` (all weights zero)."""
    net = dqn.QNetwork(num_actions, (4,))
    p = jax.tree.map(jnp.zeros_like, net.init(jax.random.key(0), jnp.zeros((2,))))
    bias = p["params"]["Dense_1"]["bias"].at[action].set(1.0)
    p["params"]["Dense_1"]["bias"] = bias
    return net, p


def test_monte_carlo_test_of_fixed_policies_has_the_exact_answer(chain):
    env, params = chain
    net, _ = fixed_policy(0)
    greedy = jax.jit(dqn.make_success_rate(env, params, net, runs=64, random_action_prob=0.0))
    for action, expected in ((0, 1.0), (1, 0.0)):  # always +h reaches the goal; -h falls off
        assert float(greedy(jax.random.key(0), fixed_policy(action)[1])) == expected
    # All-random actions: a random walk on the 11 lattice points (starts 0..0.9 uniform, the
    # goal at 1, a step below 0 fails, a 30-step cap), the same test as the tabular chain of
    # 11 vertices at random_action_prob 1, whose exact success `bounds.policy_success` gives
    # (0.373). The 4096-run rate must lie within 4.5 standard errors of it.
    chain11 = chain_level(11)
    model = bounds.failure_model(evaluate.stack_hierarchy([chain11], [], []))
    exact = bounds.policy_success(model, np.zeros((11, 2)), np.asarray(chain11.start), 1.0,
                                  params.max_steps_in_episode)
    runs = 4096  # 4.5 standard errors = 0.034 (256 runs: 0.14)
    net, p = fixed_policy(0)
    rate = dqn.make_success_rate(env, params, net, runs=runs, random_action_prob=1.0)
    assert_near_exact(jax.jit(rate)(jax.random.key(0), p), exact, runs)


def test_epsilon_anneals_linearly_then_holds():
    p = dqn.DQNParams(learning_rate=1e-3, gamma=0.9, eps_start=1.0, eps_end=0.1,
                      eps_decay_steps=100.0, tau=1.0, reward_scale=1.0)
    assert [float(dqn.epsilon(p, t)) for t in (0, 50, 100, 1000)] == pytest.approx(
        [1.0, 0.55, 0.1, 0.1])


def test_bad_training_settings_name_the_setting():
    good = dqn.TrainConfig(num_envs=4, total_steps=800, chunks=2, buffer_size=100, batch_size=8,
                           learning_starts=8, train_every=2, target_every=10, hidden=(8,))
    dqn.check_train_config(good)
    for change, message in (({"total_steps": 810}, "dqn.total_steps=810 must be a multiple"),
                            ({"num_envs": 0}, "dqn.num_envs must be a positive integer"),
                            ({"learning_starts": 2}, "dqn.learning_starts must be"),
                            ({"target_every": 5}, "dqn.train_every=2 must divide"),
                            ({"hidden": ()}, "dqn.hidden")):
        with pytest.raises(ConfigError, match=message):
            dqn.check_train_config(good._replace(**change))
    cfg = schema.Config()
    cfg.dqn.cl_source = "oracle"
    with pytest.raises(ConfigError, match="dqn.cl_source must be"):
        validation.validate(cfg)


def test_the_configs_dqn_defaults_are_the_best_of_the_recorded_sweep():
    doc = json.loads((ROOT / "benchmarks" / "dqn.json").read_text())
    q = schema.Config().dqn
    assert {k: getattr(q, k) for k in doc["best_setting"]} == doc["best_setting"]
    # The sweep tuned on seeds other than the reported ones.
    assert not set(doc["sweep"]["seeds"]) & set(doc["dqn"]["seeds"])


@pytest.mark.slow
def test_dqn_learns_the_chain_and_a_batch_of_seeds_equals_each_seed_alone(chain):
    env, params = chain
    tc = dqn.TrainConfig(num_envs=4, total_steps=4000, chunks=2, buffer_size=2000,
                         batch_size=32, learning_starts=200, train_every=1, target_every=25,
                         hidden=(16,))
    p = dqn.DQNParams(learning_rate=3e-3, gamma=0.9, eps_start=1.0, eps_end=0.05,
                      eps_decay_steps=2000.0, tau=1.0, reward_scale=10.0)
    net, train = dqn.make_train(env, params, tc)
    keys, batch = trained_two_seeds_alone_and_batched(train, p)
    rate = jax.jit(jax.vmap(dqn.make_success_rate(env, params, net, 200, 0.05)))
    final = jax.tree.map(lambda x: x[:, -1], batch.snapshots)
    assert np.all(np.asarray(rate(keys, final)) >= 0.9)


@pytest.mark.slow
def test_experiment_paper_dqn_runs_at_a_tiny_size(tmp_path, panel_cache):
    run_dir = tmp_path / "dqn"
    cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), "experiment=paper_dqn",
           "progress=false", "num_seeds=2", "evaluation.runs=32",
           "discretization.h=[1.0,0.5]", "discretization.g_f=0.5", "discretization.M=2",
           "dqn.total_steps=1024", "dqn.chunks=2", "dqn.num_envs=8", "dqn.learning_starts=64",
           "dqn.buffer_size=512", "dqn.hidden=[8]", "dqn.target_every=4", "dqn.train_every=2",
           f"hydra.run.dir={run_dir}", f"panel.cache_dir={panel_cache}"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, PYTHONHASHSEED="0"))
    assert proc.returncode == 0, proc.stderr
    s = json.loads((run_dir / "summary.json").read_text())
    d = s["dqn"]
    assert s["complete"] and d["seeds"] == [0, 1]
    assert [c[0] for c in d["success_curve_transitions"]] == [512, 1024]
    assert all(0.0 <= c[1] <= 1.0 for c in d["success_curve_transitions"])
    assert s["final_goal_band"] == pytest.approx(0.025)  # goal.band x g_f^(M-1)
    assert s["spacing"] == [0.5, 0.25]  # the finest level's h^M


def test_the_tuning_sweep_ranks_every_fourth_snapshot_and_always_the_last():
    from multires_q.experiment.function_approximation import snapshot_picks

    assert snapshot_picks(20, 4) == [3, 7, 11, 15, 19]
    assert snapshot_picks(10, 4) == [3, 7, 9]
    assert snapshot_picks(2, 4) == [1]  # fewer chunks than the stride (was an IndexError)
