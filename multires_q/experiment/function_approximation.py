"""The function-approximation baselines as experiments: build the env, train every seed, test
every snapshot.

`run_dqn_experiment(cfg, run_dir)` is what `learner=dqn` runs through
`multires_q.experiment.cli` (`experiment=paper_dqn`, `four_dof_dqn`), and `run_ppo_experiment`
what `learner=ppo` runs (`experiment=four_dof_ppo`); `sweep(cfg)` and `ppo_sweep(cfg)` are the
tuning sweeps of `experiments/benchmark.py dqn` and `... function_approximation`. All use the
multiresolution agent's goal (g, final band delta^M), its Monte Carlo test
(`evaluation.runs`, `evaluation.random_action_prob`) and its seeds (`seed`, `num_seeds`); the
sweeps tune on `dqn.tuning.seeds` / `ppo.tuning.seeds`, disjoint from the reported ones.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.agents import dqn, ppo
from multires_q.core.io import write_json
from multires_q.core.rng import Purpose, purpose_keys
from multires_q.envs.gymnax_env import continuous_airfoil
from multires_q.experiment.provenance import (
    config_fingerprint,
    prepare_run_dir,
    provenance,
    result_config,
)
from multires_q.reporting import run_summary
from multires_q.settings import adapter, limits, schema
from multires_q.settings.validation import validate

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from pathlib import Path

    from multires_q.envs.gymnax_env import ContinuousAirfoil, ShapeParams

log = logging.getLogger("multires_q")


def build_env(cfg: schema.Config, cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
              task: schema.ContinuousTaskConfig | None = None
              ) -> tuple[ContinuousAirfoil, ShapeParams]:
    """The continuous-shape env of `task` (default `cfg.dqn`: spacing, c_l source and table,
    starts) and its params."""
    q = cfg.dqn if task is None else task
    env = continuous_airfoil(cfg, spacing=q.spacing, cl_source=q.cl_source, cl_fn=cl_fn,
                             table_spacing=q.table_spacing, start=q.start,
                             cl_interpolation=q.cl_interpolation)
    return env, env.default_params


def settings(q: schema.DQNConfig, **replace: int | float | Sequence[int]
             ) -> tuple[dqn.TrainConfig, dqn.DQNParams]:
    """Static `TrainConfig` and traced `DQNParams` from the config (fields overridable)."""
    values = {**dataclasses.asdict(q), **replace}
    tc = dqn.TrainConfig(num_envs=values["num_envs"], total_steps=values["total_steps"],
                         chunks=values["chunks"], buffer_size=values["buffer_size"],
                         batch_size=values["batch_size"],
                         learning_starts=values["learning_starts"],
                         train_every=values["train_every"], target_every=values["target_every"],
                         hidden=tuple(values["hidden"]))
    p = dqn.DQNParams(learning_rate=values["learning_rate"], gamma=values["gamma"],
                      eps_start=values["eps_start"], eps_end=values["eps_end"],
                      eps_decay_steps=values["eps_decay_fraction"] * values["total_steps"],
                      tau=values["tau"], reward_scale=values["reward_scale"])
    return tc, p


def ppo_settings(q: schema.PPOConfig, **replace: int | float | Sequence[int]
                 ) -> tuple[ppo.TrainConfig, ppo.PPOParams]:
    """Static `ppo.TrainConfig` and traced `ppo.PPOParams` from the config (fields overridable)."""
    values = {**dataclasses.asdict(q), **replace}
    tc = ppo.TrainConfig(num_envs=values["num_envs"], num_steps=values["num_steps"],
                         total_steps=values["total_steps"], chunks=values["chunks"],
                         update_epochs=values["update_epochs"],
                         num_minibatches=values["num_minibatches"],
                         hidden=tuple(values["hidden"]))
    p = ppo.PPOParams(learning_rate=values["learning_rate"],
                      anneal_lr=float(values["anneal_lr"]), gamma=values["gamma"],
                      gae_lambda=values["gae_lambda"], clip_eps=values["clip_eps"],
                      ent_coef=values["ent_coef"], vf_coef=values["vf_coef"],
                      max_grad_norm=values["max_grad_norm"],
                      reward_scale=values["reward_scale"])
    return tc, p


def train_and_test(env: ContinuousAirfoil, env_params: ShapeParams,
                   tc: dqn.TrainConfig | ppo.TrainConfig, p: dqn.DQNParams | ppo.PPOParams,
                   seeds: Sequence[int], runs: int, random_action_prob: float,
                   snapshots: Sequence[int] | None = None) -> dict:
    """Train every seed (and every setting, when `p`'s leaves have a leading [H] axis) in one
    jitted call, then test the chosen snapshots (default all) in another; the agent (DQN or
    PPO) is the one whose settings `tc` are. PPO's snapshots are tested greedy on the policy's
    logits, the DQN's on Q.

    Returns: success float[H?, seeds, snapshots], transitions per snapshot, timings, and the
    last tested snapshot's runs one by one (`outcomes`: `dqn.make_test_outcomes`' arrays, each
    [H?, seeds, runs]); the success rates are those runs' means.
    """
    agent = ppo if isinstance(tc, ppo.TrainConfig) else dqn
    network, train = agent.make_train(env, env_params, tc)
    outcomes = dqn.make_test_outcomes(env, env_params, network, runs, random_action_prob)
    train_keys = purpose_keys(seeds, Purpose.DQN_TRAIN, 0)
    eval_keys = purpose_keys(seeds, Purpose.DQN_EVAL, 0)
    batched = np.ndim(p.learning_rate) > 0
    f = jax.vmap(train, in_axes=(0, None))
    if batched:
        f = jax.vmap(f, in_axes=(None, 0))
    t0 = time.perf_counter()
    compiled = jax.jit(f).lower(train_keys, p).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(train_keys, p))
    run_s = time.perf_counter() - t0
    picks = np.arange(tc.chunks) if snapshots is None else np.asarray(snapshots)
    snap_axis = 2 if batched else 1  # leaves: [H?, seeds, chunks, ...]
    nets = jax.tree.map(lambda x: jnp.take(x, picks, axis=snap_axis), out.snapshots)
    # One key per (seed, snapshot), the same for every setting of a sweep.
    snap_keys = jax.vmap(lambda k: jax.random.split(k, tc.chunks)[picks])(eval_keys)
    g = jax.vmap(jax.vmap(outcomes))  # [seeds, snapshots, runs]
    if batched:
        g = jax.vmap(g, in_axes=(None, 0))
    t0 = time.perf_counter()
    runs_out = [np.asarray(a) for a in jax.jit(g)(snap_keys, nets)]
    eval_s = time.perf_counter() - t0
    # As dqn.make_success_rate: the float32 mean of the runs' successes (counts of 0/1: exact).
    success = runs_out[0].mean(-1, dtype=np.float32)
    transitions = agent.transitions_at_snapshots(tc)
    return {"success": success, "transitions": [transitions[i] for i in picks],
            "outcomes": [a[..., -1, :] for a in runs_out],
            "episodes": np.asarray(out.episodes), "loss": np.asarray(out.loss),
            "compile_s": compile_s, "train_s": run_s, "eval_s": eval_s}


def result_fields(res: dict, tc: dqn.TrainConfig, seeds: Sequence[int]) -> dict:
    """The DQN's curve (mean and 95 % t-interval over seeds), final success, timings."""
    curve = run_summary.success_curve(res["transitions"], res["success"])
    final = run_summary.seed_interval(res["success"][:, -1])
    return {"seeds": list(seeds), "success_curve_transitions": curve,
            "final_success": final,
            "transitions_to_98": run_summary.episodes_to_target(curve),
            "episodes_per_snapshot": np.asarray(res["episodes"]).mean(0).tolist(),
            "td_loss_per_snapshot": np.asarray(res["loss"]).mean(0).tolist(),
            "timings_s": {"compile": res["compile_s"], "train": res["train_s"],
                          "evaluation": res["eval_s"]},
            "train_config": tc._asdict()}


def run_dqn_experiment(cfg: schema.Config, run_dir: Path,
                       cl_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """Train and test the configured DQN on the run's seeds; write summary.json."""
    return run_function_approximation(cfg, run_dir, "dqn", cl_fn)


def run_ppo_experiment(cfg: schema.Config, run_dir: Path,
                       cl_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """Train and test the configured PPO on the run's seeds; write summary.json."""
    return run_function_approximation(cfg, run_dir, "ppo", cl_fn)


def run_function_approximation(cfg: schema.Config, run_dir: Path, agent: str,
                               cl_fn: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """Train and test `agent` ("dqn" or "ppo", settings `cfg.<agent>`) on the run's seeds;
    write summary.json with its learning curve, final success and where its test runs end."""
    t_start = time.perf_counter()
    validate(cfg)
    q = getattr(cfg, agent)
    limits.check_dqn(cfg, task=q, group=agent)  # the c_l table's size and memory, before any work
    run_dir = prepare_run_dir(cfg, run_dir)
    t_env = time.perf_counter()
    env, env_params = build_env(cfg, cl_fn, task=q)
    table_s = time.perf_counter() - t_env
    tc, p = settings(q) if agent == "dqn" else ppo_settings(q)
    seeds = adapter.seeds(cfg)
    log.info("%s: %s transitions per seed, %d seeds, spacing %s, step cap %d", agent,
             tc.total_steps, len(seeds), [float(h) for h in env.h],
             int(env_params.max_steps_in_episode))
    res = train_and_test(env, env_params, tc, p, seeds, cfg.evaluation.runs,
                         cfg.evaluation.random_action_prob)
    fields = result_fields(res, tc, seeds)
    fields["timings_s"]["table"] = table_s
    fields["plant_evaluations"] = 0 if env.lift is None else int(np.size(env.lift.values))
    fields["table_shape"] = None if env.lift is None else list(np.shape(env.lift.values))
    fields["failures"] = test_outcomes(res, cfg.airfoil.axes)
    doc = {"complete": False, "config_fingerprint": config_fingerprint(cfg), "name": cfg.name,
           "goal": cfg.goal.value, "final_goal_band": float(env_params.goal_band),
           "step_cap": int(env_params.max_steps_in_episode), "spacing": list(map(float, env.h)),
           agent: fields, "config": result_config(cfg), "provenance": provenance()}
    doc["timings_s"] = {"total": time.perf_counter() - t_start}
    doc["complete"] = True
    write_json(run_dir / "summary.json", doc)
    final = doc[agent]["final_success"]
    log.info("%s: final success %.3f [%.3f, %.3f]; %s", agent, final["mean"], final["lower"],
             final["upper"], run_dir)
    return doc


def test_outcomes(res: dict, axes: Sequence[str]) -> dict:
    """Where the last snapshot's test runs end, summed over seeds: success, a step out of the
    box (through which face), or the step cap; the very runs of the reported success."""
    success, left, face, capped, steps = res["outcomes"]
    faces = {}
    for i, name in enumerate(axes):
        for j, side in enumerate(("lower", "upper")):
            n = int(np.sum(left & (face == 2 * i + j)))
            if n:
                faces[f"{name} {side}"] = n
    return {"runs": int(success.size), "success": int(success.sum()),
            "left_domain": int(left.sum()), "left_domain_faces": faces,
            "step_cap": int(capped.sum()),
            "mean_steps_of_successes": float(steps[success].mean()) if success.any() else None}


def snapshot_picks(chunks: int, every: int) -> list[int]:
    """The snapshots a tuning run ranks by: every `every`-th of `chunks`, and always the last."""
    picks = list(range(every - 1, chunks, every))
    if not picks or picks[-1] != chunks - 1:  # fewer chunks than `every`: the last one alone
        picks.append(chunks - 1)
    return picks


def sweep(cfg: schema.Config, cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
          snapshots_every: int = 4) -> list[dict]:
    """Every combination of the `dqn.tuning` grids on `dqn.tuning.seeds`, ranked by the mean
    success over every `snapshots_every`-th snapshot (an area under the learning curve).

    Static settings (hidden widths, train_every) are one compile each; the traced ones
    (learning rate, reward scale, gamma) are vmapped inside it.
    """
    q, grid = cfg.dqn, cfg.dqn.tuning
    env, env_params = build_env(cfg, cl_fn)
    picks = snapshot_picks(q.chunks, snapshots_every)
    traced = list(itertools.product(grid.learning_rate, grid.reward_scale, grid.gamma))
    rows = []
    for hidden, train_every in itertools.product(grid.hidden, grid.train_every):
        tc, p = settings(q, hidden=hidden, train_every=train_every)
        p = p._replace(learning_rate=jnp.array([t[0] for t in traced]),
                       reward_scale=jnp.array([t[1] for t in traced]),
                       gamma=jnp.array([t[2] for t in traced]))
        p = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (len(traced),)), p)
        res = train_and_test(env, env_params, tc, p, grid.seeds, grid.runs,
                             cfg.evaluation.random_action_prob, snapshots=picks)
        for i, (lr, rs, gamma) in enumerate(traced):
            s = res["success"][i]  # [seeds, snapshots]
            rows.append({"hidden": list(hidden), "train_every": train_every,
                         "learning_rate": lr, "reward_scale": rs, "gamma": gamma,
                         "mean_success_over_snapshots": float(s.mean()),
                         "final_success": float(s[:, -1].mean()),
                         "curve": s.mean(0).tolist(), "transitions": res["transitions"]})
        log.info("dqn sweep: hidden %s train_every %d: compile %.1f s, train %.1f s, "
                 "eval %.1f s", hidden, train_every, res["compile_s"], res["train_s"],
                 res["eval_s"])
    rows.sort(key=lambda r: (-r["mean_success_over_snapshots"], -r["final_success"]))
    return rows


def ppo_sweep(cfg: schema.Config, cl_fn: Callable[[np.ndarray], np.ndarray] | None = None,
              snapshots_every: int = 4) -> list[dict]:
    """Every combination of the `ppo.tuning` grids on `ppo.tuning.seeds`, ranked as `sweep`
    ranks the DQN's (mean success over every `snapshots_every`-th snapshot).

    Hidden widths are one compile each; learning rate, entropy coefficient and gamma are
    vmapped inside it.
    """
    q, grid = cfg.ppo, cfg.ppo.tuning
    env, env_params = build_env(cfg, cl_fn, task=q)
    picks = snapshot_picks(q.chunks, snapshots_every)
    traced = list(itertools.product(grid.learning_rate, grid.ent_coef, grid.gamma))
    rows = []
    for hidden in grid.hidden:
        tc, p = ppo_settings(q, hidden=hidden)
        p = p._replace(learning_rate=jnp.array([t[0] for t in traced]),
                       ent_coef=jnp.array([t[1] for t in traced]),
                       gamma=jnp.array([t[2] for t in traced]))
        p = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x), (len(traced),)), p)
        res = train_and_test(env, env_params, tc, p, grid.seeds, grid.runs,
                             cfg.evaluation.random_action_prob, snapshots=picks)
        for i, (lr, ent, gamma) in enumerate(traced):
            s = res["success"][i]  # [seeds, snapshots]
            rows.append({"hidden": list(hidden), "learning_rate": lr, "ent_coef": ent,
                         "gamma": gamma, "mean_success_over_snapshots": float(s.mean()),
                         "final_success": float(s[:, -1].mean()),
                         "curve": s.mean(0).tolist(), "transitions": res["transitions"]})
        log.info("ppo sweep: hidden %s: compile %.1f s, train %.1f s, eval %.1f s", hidden,
                 res["compile_s"], res["train_s"], res["eval_s"])
    rows.sort(key=lambda r: (-r["mean_success_over_snapshots"], -r["final_success"]))
    return rows
