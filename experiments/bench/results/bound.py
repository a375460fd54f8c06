"""The 3-D and 4-D composite agents against the best success any policy has under the test.

For `experiment=three_dof` and `four_dof`: the exact best success of any policy
(`bounds.max_success`, per level and composite), the exact success of Q* (gamma 0.9, 0.99) and
of the best epsilon-soft table of `SOFT`'s settings (`bounds.soft_optimal_q`), and for each
learner of `LEARNERS` its Monte Carlo composite success beside the exact one of its learned
tables (`bounds.policy_success`, per seed). Where each fails (`failures.failure_causes`: face,
level, greedy or random step, step cap; by how many domain faces the start vertex lies on),
for the learners (mean over seeds), Q* and the best policy. Host time of each computation.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.helpers import common

EXPERIMENTS = ("three_dof", "four_dof")
# The on-policy learner prices in the test's random actions (a step off a face costs the
# boundary penalty), so it keeps level 1's runs off the faces that Q* walks along.
SOFT = {"algorithm": "expected_sarsa", "gamma": 0.95, "boundary_penalty": -1.0}
SOFT_OVERRIDES = ("agent.algorithm=expected_sarsa", "agent.gamma=0.95", "env.boundary_penalty=-1.0")
# Three times the experiment's episodes (the on-policy learner converges more slowly), epsilon
# held at the test's 5 % for the last fifth: with 100,000 in 4-D one seed in five still loops on
# level 2 until the step cap (1.3 %), with 150,000 none does.
EPISODES = {"three_dof": ("agent.episodes_per_level=60000", "agent.record_every=3000",
                          "agent.eps_hold_episodes=12000"),
            "four_dof": ("agent.episodes_per_level=150000", "agent.record_every=7500",
                         "agent.eps_hold_episodes=30000")}
LEARNERS = {"q_learning": lambda name: (),
            "expected_sarsa, gamma 0.95, penalty -1": lambda name: SOFT_OVERRIDES + EPISODES[name]}
TARGET = 0.99  # composite success (the paper's)
NEAR = 0.005  # or within this of the best any policy can do


class Chains:
    """One experiment's levels, the test's chains and its settings, built once."""

    def __init__(self, name: str, cache: Path):
        from multires_q.discretization import crosslevel
        from multires_q.learning import bounds, evaluate
        from multires_q.learning.level_env import level_tables
        from multires_q.settings import adapter

        self.cfg = cfg = common.typed_config([f"experiment={name}", f"panel.cache_dir={cache}"])
        self.levels = adapter.build_levels(cfg)
        maps = crosslevel.level_maps(self.levels)
        self.tables = [level_tables(lv) for lv in self.levels]
        self.env = [adapter.env_params(lv.grid, cfg) for lv in self.levels]
        self.caps = [int(p.max_steps) for p in self.env]
        self.eps = float(cfg.evaluation.random_action_prob)
        self.model = bounds.failure_model(
            evaluate.stack_hierarchy(self.tables, maps.up[:-1], maps.down[1:]))
        self.level_models = [bounds.failure_model(evaluate.stack_hierarchy([t], [], []))
                             for t in self.tables]
        self.starts = [np.asarray(t.start) for t in self.tables]

    def stack(self, qs) -> np.ndarray:
        """Per-level tables [S_j, A] padded and stacked to [M, S_max, A] (float64)."""
        size = self.model.size
        return np.stack([np.pad(np.asarray(q, np.float64), ((0, size - q.shape[0]), (0, 0)))
                         for q in qs])

    def exact(self, qs) -> dict:
        """Exact success of one table per level: each level alone and the composite agent."""
        from multires_q.learning import bounds

        return {"levels": [bounds.policy_success(m, np.asarray(q), s, self.eps, c)
                           for m, q, s, c in zip(self.level_models, qs, self.starts, self.caps,
                                                 strict=True)],
                "composite": bounds.policy_success(self.model, self.stack(qs), self.starts[0],
                                                   self.eps, sum(self.caps))}


def timed(fn, *args, **kwargs):
    """(fn(*args, **kwargs), its wall seconds)."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def faces_touched(h: Chains, starts: np.ndarray) -> np.ndarray:
    """How many faces of the domain each level-1 start vertex lies on."""
    grid = h.levels[0].grid
    ijk = grid.multi_index(starts)
    return ((ijk == 0) | (ijk == np.asarray(grid.shape) - 1)).sum(axis=1)


def faces_bound(h: Chains) -> dict:
    """The most any policy can score given only how many faces each start vertex lies on.

    Level 1 spans the domain. A step changes one coordinate by one lattice step, so the number
    m of faces a run lies on drops by at most 1 per step, and on m faces a random action leaves
    through one of them w.p. m eps / A whatever the policy. To reach a pseudo-goal inside the
    domain from m = k the run must come down to 0, so by induction on k its success is at most
    prod_{j=1..k} (1 - j eps / A); averaged over the starts (valid when no level-1 pseudo-goal
    lies on a face, which `valid` checks).
    """
    starts = np.flatnonzero(h.starts[0])
    k = faces_touched(h, starts)
    goals_on_faces = int((faces_touched(h, np.flatnonzero(np.asarray(h.tables[0].goal))) > 0)
                         .sum())
    r = h.eps / h.levels[0].grid.n_actions
    survive = np.array([np.prod(1 - r * np.arange(1, j + 1)) for j in range(k.max() + 1)])
    return {"bound": float(survive[k].mean()), "valid": goals_on_faces == 0,
            "pseudo_goals_on_faces": goals_on_faces,
            "starts_by_faces": {str(j): int((k == j).sum()) for j in range(k.max() + 1)}}


def causes_summary(h: Chains, fc) -> dict:
    """A `FailureCauses` as JSON: totals, each face that fails, failure by start region."""
    axes = h.cfg.airfoil.axes
    leave = np.asarray(fc.leave)
    faces = [{"level": j + 1, "axis": axes[a // 2], "side": "upper" if a % 2 == 0 else "lower",
              "greedy": float(leave[j, a, 0]), "random": float(leave[j, a, 1])}
             for j in range(leave.shape[0]) for a in range(leave.shape[1])
             if leave[j, a].sum() > 1e-7]
    touched = faces_touched(h, fc.starts)
    n, total = fc.starts.size, float(fc.start_failure.sum())
    by_faces = {str(k): {"starts": int((touched == k).sum()),
                         "mean_failure": float(fc.start_failure[touched == k].mean()),
                         "share_of_failure": float(fc.start_failure[touched == k].sum() / total)}
                for k in np.unique(touched)}
    worst = np.argsort(-fc.start_failure, kind="stable")[:5]
    coords = h.levels[0].grid.coords(fc.starts[worst])
    return {"success": fc.success, "failure": 1 - fc.success,
            "leave_random": float(leave[..., 1].sum()), "leave_greedy": float(leave[..., 0].sum()),
            "leave_by_level": leave.sum(axis=(1, 2)).tolist(),
            "cap": float(np.sum(fc.cap)), "cap_by_level": np.asarray(fc.cap).tolist(),
            "faces": faces, "by_start_faces": by_faces, "starts": n,
            "worst_starts": [{"start": c.tolist(), "failure": float(fc.start_failure[w])}
                             for c, w in zip(coords, worst, strict=True)]}


def mean_causes(fcs):
    """The seed-mean of `FailureCauses` (every field is linear in probability)."""
    from multires_q.learning.failures import FailureCauses

    return FailureCauses(np.mean([f.leave for f in fcs], 0), np.mean([f.cap for f in fcs], 0),
                         float(np.mean([f.success for f in fcs])),
                         np.mean([f.start_failure for f in fcs], 0), fcs[0].starts)


def references(h: Chains) -> dict:
    """The best any policy can do, Q* and the best epsilon-soft table, exactly, with timings."""
    from multires_q.learning import bounds, failures, planning

    cap, start, t = sum(h.caps), h.starts[0], {}
    best, t["max_success_composite"] = timed(bounds.max_success, h.model, start, h.eps, cap)
    levels, t["max_success_levels"] = timed(
        lambda: [bounds.max_success(m, s, h.eps, c)
                 for m, s, c in zip(h.level_models, h.starts, h.caps, strict=True)])
    actions, t["best_actions"] = timed(failures.best_actions, h.model, h.eps, cap)
    best_fc, t["best_failure_map"] = timed(failures.failure_causes, h.model, start, h.eps, cap,
                                           actions=actions)
    out = {"max_success": {"composite": best, "levels": levels,
                           "failures": causes_summary(h, best_fc)},
           "faces_bound": faces_bound(h), "q_star": {}}
    for g in (0.9, 0.99):
        qs, t[f"q_star_{g}"] = timed(lambda g=g: [planning.optimal_q(tb, p, g)
                                                  for tb, p in zip(h.tables, h.env, strict=True)])
        out["q_star"][str(g)], t[f"q_star_{g}_exact"] = timed(h.exact, qs)
        if g == 0.9:
            fc = failures.failure_causes(h.model, start, h.eps, cap, q=h.stack(qs))
            out["q_star"]["0.9"]["failures"] = causes_summary(h, fc)
    soft_env = [p._replace(boundary_penalty=SOFT["boundary_penalty"]) for p in h.env]
    qs, t["epsilon_soft"] = timed(lambda: [bounds.soft_optimal_q(tb, p, SOFT["gamma"], h.eps)
                                           for tb, p in zip(h.tables, soft_env, strict=True)])
    out["epsilon_soft"] = {"settings": SOFT, **h.exact(qs)}
    out["timings_s"] = t
    return out


def run_learner(name: str, extra, run_dir: Path, cache: Path, num_seeds: int) -> float:
    """One learner's run of experiment `name` (no baseline, flights or ceiling); wall s."""
    return common.run_script(f"experiment={name}", f"num_seeds={num_seeds}",
                             f"hydra.run.dir={run_dir}", f"panel.cache_dir={cache}",
                             "baseline.enabled=false", "operational.enabled=false",
                             "evaluation.ceiling_runs=0", *extra)


def learned_row(h: Chains, run_dir: Path, extra, wall: float) -> dict:
    """A run's Monte Carlo composite, the exact success of its tables and where they fail."""
    from multires_q.learning import failures

    summary = json.loads((run_dir / "summary.json").read_text())
    z = np.load(run_dir / "q_tables.npz")
    t0 = time.perf_counter()
    fcs, levels = [], []
    for s in range(len(summary["seeds"])):
        qs = [z[f"level{j + 1}_q"][s] for j in range(len(h.tables))]
        fcs.append(failures.failure_causes(h.model, h.starts[0], h.eps, sum(h.caps),
                                           q=h.stack(qs)))
        levels.append(h.exact(qs)["levels"])
    per_seed = [f.success for f in fcs]
    return {"overrides": list(extra), "wall_s": wall, "num_seeds": len(per_seed),
            "composite_monte_carlo": summary["composite_success"],
            "composite_exact": {"mean": float(np.mean(per_seed)), "per_seed": per_seed},
            "levels_exact_mean": np.mean(levels, 0).tolist(),
            "failures": causes_summary(h, mean_causes(fcs)),
            "exact_s": time.perf_counter() - t0}


def experiment_row(name: str, tmp: Path, num_seeds: int) -> dict:
    """One experiment: its learners' runs, then every exact number of its hierarchy."""
    cache, walls = tmp / f"{name}_panel", {}
    for k, (learner, extra) in enumerate(LEARNERS.items()):  # the first fills the panel cache
        walls[learner] = run_learner(name, extra(name), tmp / f"{name}_{k}", cache, num_seeds)
    h = Chains(name, cache)
    learned = {learner: learned_row(h, tmp / f"{name}_{k}", extra(name), walls[learner])
               for k, (learner, extra) in enumerate(LEARNERS.items())}
    ref = references(h)
    bound = ref["max_success"]["composite"]
    best = max(r["composite_exact"]["mean"] for r in learned.values())
    return {"states": [lv.n_states for lv in h.levels], "step_caps": h.caps, "epsilon": h.eps,
            **ref, "learners": learned,
            "outcome": {"max_success": bound, "best_composite_exact": best, "target": TARGET,
                        "near": NEAR, "met": best >= min(TARGET, bound - NEAR)}}


def bench_bound(num_seeds: int = 5) -> dict:
    """Every experiment of `EXPERIMENTS` (module docstring)."""
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in EXPERIMENTS:
            rows[name] = row = experiment_row(name, Path(tmp), num_seeds)
            for learner, r in row["learners"].items():
                f = r["failures"]
                print(f"{name} {learner:40s} composite MC {r['composite_monte_carlo']['mean']:.4f}"
                      f" exact {r['composite_exact']['mean']:.4f}; failures: faces "
                      f"{f['leave_random']:.4f} random, {f['leave_greedy']:.4f} greedy, cap "
                      f"{f['cap']:.4f}", flush=True)
            q, best = row["q_star"], row["max_success"]
            print(f"{name}: best any policy {best['composite']:.4f} (levels "
                  f"{', '.join(f'{x:.4f}' for x in best['levels'])}), Q* "
                  f"{q['0.9']['composite']:.4f} / {q['0.99']['composite']:.4f}, eps-soft "
                  f"{row['epsilon_soft']['composite']:.4f}; from the starts' faces alone "
                  f"{row['faces_bound']['bound']:.4f}; {row['timings_s']}", flush=True)
    return {"num_seeds": num_seeds, "soft": SOFT, "experiments": rows}


def main(args) -> dict:
    """`benchmark.py bound [--seeds N]`: writes benchmarks/bound.json."""
    started = time.perf_counter()
    result = bench_bound(num_seeds=args.seeds or 5)
    common.write_result("bound", result, started)
    return result
