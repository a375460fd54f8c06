"""PPO (PureJaxRL style) and the four-variable continuous task the function approximators learn.

Exact answers where there are some: GAE against a loop written from its definition, the tensor
cubic reproducing cubic polynomials, the test's outcome counts adding up to its success rate.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import continuous_chain, trained_two_seeds_alone_and_batched

import multires_q.envs as envs
from multires_q.agents import dqn, ppo
from multires_q.core.errors import ConfigError
from multires_q.discretization.grid import GridLevel
from multires_q.envs.interpolation import interpolate_cubic, interpolation
from multires_q.experiment import cli
from multires_q.experiment.provenance import result_config
from multires_q.settings import limits, schema, validation

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def chain():
    return continuous_chain()


def gae_loop(reward, value, done, last_value, gamma, lam):
    """GAE from its definition, one environment and step at a time (NumPy, float64)."""
    T, E = reward.shape
    adv = np.zeros((T, E))
    for e in range(E):
        running = 0.0
        for t in reversed(range(T)):
            next_value = last_value[e] if t == T - 1 else value[t + 1, e]
            live = 0.0 if done[t, e] else 1.0
            delta = reward[t, e] + gamma * next_value * live - value[t, e]
            running = delta + gamma * lam * live * running
            adv[t, e] = running
    return adv


def test_gae_is_its_definition_and_stops_at_episode_ends():
    rng = np.random.default_rng(0)
    reward, value = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    done = np.zeros((7, 3), bool)
    done[2, 0] = done[6, 1] = done[0, 2] = True
    last = rng.normal(size=3)
    got = np.asarray(ppo.gae(jnp.asarray(reward), jnp.asarray(value), jnp.asarray(done),
                             jnp.asarray(last), 0.9, 0.8))
    np.testing.assert_allclose(got, gae_loop(reward, value, done, last, 0.9, 0.8), rtol=1e-6,
                               atol=1e-6)
    # lam = 0: one-step TD errors; an episode's last step does not look past its end.
    one = np.asarray(ppo.gae(jnp.asarray(reward), jnp.asarray(value), jnp.asarray(done),
                             jnp.asarray(last), 0.9, 0.0))
    assert one[2, 0] == pytest.approx(reward[2, 0] - value[2, 0], abs=1e-6)
    assert one[1, 0] == pytest.approx(reward[1, 0] + 0.9 * value[2, 0] - value[1, 0], abs=1e-6)


def test_bad_ppo_settings_name_the_setting():
    good = ppo.TrainConfig(num_envs=4, num_steps=8, total_steps=64, chunks=2, update_epochs=2,
                           num_minibatches=2, hidden=(8,))
    ppo.check_train_config(good)
    for change, message in (({"total_steps": 70}, "ppo.total_steps=70 must be a multiple of "
                                                  "ppo.num_envs x ppo.num_steps x ppo.chunks"),
                            ({"num_minibatches": 3}, "ppo.num_minibatches=3 must divide"),
                            ({"update_epochs": 0}, "ppo.update_epochs must be a positive"),
                            ({"hidden": ()}, "ppo.hidden")):
        with pytest.raises(ConfigError, match=message):
            ppo.check_train_config(good._replace(**change))
    p = ppo.PPOParams(learning_rate=1e-3, anneal_lr=1.0, gamma=0.99, gae_lambda=0.95,
                      clip_eps=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                      reward_scale=1.0)
    ppo.check_params(p)
    with pytest.raises(ConfigError, match=r"ppo.gae_lambda must be in \[0, 1\], got 1.5"):
        ppo.check_params(p._replace(gae_lambda=1.5))
    for setting, value, message in (("ppo.clip_eps", 0.0, "ppo.clip_eps"),
                                    ("ppo.cl_interpolation", "spline",
                                     "ppo.cl_interpolation must be 'linear' or 'cubic'"),
                                    ("ppo.table_spacing", [0.1, -1.0],
                                     "ppo.table_spacing must be null or positive")):
        cfg = schema.Config()
        setattr(cfg.ppo, setting.split(".")[1], value)
        with pytest.raises(ConfigError, match=message):
            validation.validate(cfg)


@pytest.mark.slow
def test_ppo_learns_the_chain_and_a_batch_of_seeds_equals_each_seed_alone(chain):
    env, params = chain
    tc = ppo.TrainConfig(num_envs=8, num_steps=16, total_steps=4096, chunks=2,
                         update_epochs=4, num_minibatches=4, hidden=(16,))
    p = ppo.PPOParams(learning_rate=3e-3, anneal_lr=1.0, gamma=0.9, gae_lambda=0.95,
                      clip_eps=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5,
                      reward_scale=10.0)
    actor, train = ppo.make_train(env, params, tc)
    keys, batch = trained_two_seeds_alone_and_batched(train, p)
    assert ppo.transitions_at_snapshots(tc) == [2048, 4096]
    rate = jax.jit(jax.vmap(dqn.make_success_rate(env, params, actor, 200, 0.05)))
    final = jax.tree.map(lambda x: x[:, -1], batch.snapshots)
    assert np.all(np.asarray(rate(keys, final)) >= 0.9)
    # The outcome counts are the same runs: success + left + capped = runs, success = rate.
    outcomes = jax.jit(jax.vmap(dqn.make_test_outcomes(env, params, actor, 200, 0.05)))
    success, left, face, capped, _ = (np.asarray(a) for a in outcomes(keys, final))
    np.testing.assert_array_equal(success.mean(1, dtype=np.float32),
                                  np.asarray(rate(keys, final)))
    assert np.all(success.astype(int) + left + capped == 1)
    assert set(np.unique(face[left])) <= {0, 1} and np.all(face[~left] == -1)


def test_tensor_cubic_reproduces_cubics_and_the_vertices():
    grid = GridLevel((0.0, -1.0, 2.0), (1.0, 1.0, 3.0), (0.25, 0.5, 0.2))
    def f(x):
        return (x[..., 0] ** 3 - 2 * x[..., 0] * x[..., 1] ** 2 + x[..., 2] ** 3 * x[..., 1]
                + 0.5 * x[..., 0] ** 2 * x[..., 2])
    v = grid.vertices()
    table = envs.lift_grid(grid, f(v))
    cubic = jax.jit(jax.vmap(interpolation("cubic", table)))
    linear = jax.jit(jax.vmap(interpolation("linear", table)))
    rng = np.random.default_rng(1)
    x = rng.uniform(grid.lower, grid.upper, (200, 3))
    # Degree <= 3 per axis: exact, also next to the faces (one-sided stencils there).
    np.testing.assert_allclose(np.asarray(cubic(jnp.asarray(x))), f(x), rtol=0, atol=1e-12)
    assert np.abs(np.asarray(linear(jnp.asarray(x))) - f(x)).max() > 1e-3
    np.testing.assert_allclose(np.asarray(cubic(jnp.asarray(v))), f(v), rtol=0, atol=1e-12)
    small = envs.lift_grid(GridLevel((0.0,), (1.0,), (0.5,)), np.zeros(3))
    with pytest.raises(ConfigError, match="cubic' needs >= 4 table vertices per axis"):
        interpolation("cubic", small)
    with pytest.raises(ConfigError, match="cl_interpolation must be one of"):
        interpolation("quintic", small)
    assert float(interpolate_cubic(small._replace(values=jnp.zeros(4), h=jnp.array([1 / 3])),
                                   jnp.array([0.5]))) == 0.0


def four_dof(overrides=()):
    from hydra import compose, initialize_config_dir

    schema.register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


def test_the_4d_task_needs_a_coarser_table_and_says_so():
    cfg = validation.from_dictconfig(four_dof(["experiment=four_dof_dqn", "dqn.table_spacing=null",
                                           "dqn.cl_interpolation=linear"]))
    with pytest.raises(limits.SizeLimitError,
                       match=r"770,695,751 states.*coarser dqn.table_spacing with "
                             r"dqn.cl_interpolation=cubic"):
        limits.check_dqn(cfg, available_gib=20.0, task=cfg.dqn)
    limits.check_dqn(validation.from_dictconfig(four_dof(["experiment=four_dof_dqn"])),
                     available_gib=20.0)
    # A run's fingerprint sees the settings of the learner it trains, not the others'.
    tabular = result_config(validation.from_dictconfig(four_dof(["experiment=four_dof"])))
    assert "ppo" not in tabular and "dqn" not in tabular
    fitted = result_config(validation.from_dictconfig(four_dof(["experiment=four_dof_ppo"])))
    assert "ppo" in fitted and "dqn" not in fitted


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["ppo"])  # the DQN runs the same path (test_dqn, in 2-D)
def test_the_4d_function_approximation_experiments_run_at_a_tiny_size(agent, tmp_path,
                                                                       panel_cache, monkeypatch):
    size = {"dqn": ["dqn.total_steps=4000", "dqn.num_envs=8", "dqn.chunks=2",
                    "dqn.learning_starts=64", "dqn.buffer_size=1000", "dqn.hidden=[8]"],
            "ppo": ["ppo.total_steps=4096", "ppo.num_envs=8", "ppo.num_steps=16", "ppo.chunks=2",
                    "ppo.hidden=[8]"]}[agent]
    run_dir = tmp_path / agent
    dc = four_dof([f"experiment=four_dof_{agent}", "num_seeds=2", "evaluation.runs=8",
                   "progress=false", "compile_cache_dir=null",
                   f"panel.cache_dir={panel_cache}", *size])
    monkeypatch.setattr(cli, "configure_process", lambda: None)  # conftest did it (float64)
    doc = cli.run_from_dictconfig(dc, run_dir)
    d = doc[agent]
    assert doc["complete"] and d["seeds"] == [0, 1]
    assert doc["final_goal_band"] == pytest.approx(0.002) and doc["step_cap"] == 2250
    np.testing.assert_allclose(doc["spacing"], [0.08, 0.02, 0.004, 0.02])
    assert d["table_shape"] == [11, 21, 21, 25] and d["plant_evaluations"] == 11 * 21 * 21 * 25
    f = d["failures"]
    assert f["runs"] == 16 and f["success"] + f["left_domain"] + f["step_cap"] == 16
    assert sum(f["left_domain_faces"].values()) == f["left_domain"]
    assert set(f["left_domain_faces"]) <= {f"{a} {s}" for a, s in itertools.product(
        ["thickness", "camber", "camber_position", "alpha_deg"], ["lower", "upper"])}
    # The outcome map is the final snapshot's own test: its successes are the reported rate.
    assert f["success"] / 16 == pytest.approx(d["final_success"]["mean"], abs=1e-6)
