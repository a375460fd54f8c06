"""Size limits: a run that cannot fit says so before any panel solve or table allocation.

`SizeGuard(cfg)` is built at the start of a run (`check_start`). It checks, in this order:
  1. float64 resolution: every level's spacing h^j = h^1 g_f^(j-1) must be one that float64
     lattice indexing resolves on the domain (`grid.min_spacing`); M = 100 fails here;
  2. states: every level's count against `limits.max_states_per_level`, exact where its region
     is known and otherwise Eqs. 2-11 over its parent's box (`hierarchy.LevelSize`), and the
     trained baseline's grid;
  3. memory: the estimate of what the run will hold (`estimate_memory`) against
     `limits.max_memory_gib`, by default `limits.memory_fraction` of the memory available when
     the run starts.
At the start it knows level 1 exactly and level 2 as a bound over the domain; the hierarchy
builder then calls the guard (`hierarchy.build_hierarchy(check_size=...)`) with each level's
exact count and the next level's bound before that level's c_l table is computed. A run over a
limit stops with one ConfigError line: the level, its spacing, its state count, the estimated
memory, the limit and the override that raises it. Nothing is degraded silently.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, NamedTuple

from multires_q.core.errors import SizeLimitError
from multires_q.discretization.grid import min_spacing, single_resolution_counts, states_bound
from multires_q.discretization.hierarchy import LevelSize
from multires_q.drivers.ceiling import CEILING_MAX_STATES
from multires_q.settings import adapter, schema

if TYPE_CHECKING:
    from collections.abc import Iterable

GIB = 1024**3
# The JAX runtime and its compiled programs: the smoke run peaks at 0.81 GiB resident on CPU
# (its tables are a few kB). Each panel worker adds about 0.63 GiB (README, "Benchmarks"); the
# two of them run for tables of at least 8 x 512 points (`panel.lift_table`).
RUNTIME_GIB = 0.85
PANEL_WORKER_GIB = 0.65
PANEL_WORKERS_FROM = 8 * 512


class MemoryLimit(NamedTuple):
    """The memory limit in GiB and where it came from (for the error message and the summary)."""

    gib: float
    source: str


def available_memory_gib() -> float:
    """Memory available to a new process now: MemAvailable, else free pages (os.sysconf)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024 / GIB
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / GIB


def memory_limit(cfg: schema.Config, available_gib: float | None = None) -> MemoryLimit:
    """`limits.max_memory_gib`, or `limits.memory_fraction` of the memory available now."""
    lim = cfg.limits
    if lim.max_memory_gib is not None:
        return MemoryLimit(float(lim.max_memory_gib), "limits.max_memory_gib")
    avail = available_memory_gib() if available_gib is None else available_gib
    return MemoryLimit(lim.memory_fraction * avail,
                       f"limits.memory_fraction={lim.memory_fraction:g} of {avail:.1f} GiB "
                       f"available at start")


def fmt_numbers(values: Iterable[float]) -> str:
    """Numbers a person reads, to 6 significant digits (0.5 * 0.2**2 prints as 0.02)."""
    return ", ".join(f"{v:.6g}" for v in values)


def fmt_box(lower: Iterable[float], upper: Iterable[float]) -> str:
    """A box as [lo, hi] x [lo, hi], rounded for reading."""
    return " x ".join(f"[{lo:.6g}, {hi:.6g}]" for lo, hi in zip(lower, upper, strict=True))


def _fmt_states(n: int) -> str:
    return f"{n:,}" if n < 10**15 else f"{float(n):.3g}"


# ----------------------------------------------------------------------------- memory estimate
def _grid_bytes(states: int, ndim: int) -> dict[str, float]:
    """Host and device bytes of one grid's tables (lift table and neighbour table)."""
    actions = 2 * ndim
    return {
        # vertices and their multi-index (float64/int64 [S, N]), the airfoil points and the
        # cached copy (float64 [S, 4] twice), c_l (float64), region and pseudo-goal masks.
        "lift_tables": states * (16 * ndim + 64 + 8 + 2),
        # neighbour table int32 [S, 2N] on the host and in LevelTables, with the int64
        # temporaries of GridLevel.neighbors, start/goal masks and the cross-level maps.
        "neighbour_tables": states * (2 * 4 * actions + 8 * ndim + 48 + 2 + 8),
    }


def _learner_bytes(states: int, ndim: int, seeds: int, episodes: int, record_every: int,
                   q_bytes: int, keep_snapshots: bool) -> dict[str, float]:
    """Q tables of one learner (all seeds) and its snapshots, if kept."""
    from multires_q.drivers.training import chunks_per_call

    row = seeds * states * 2 * ndim * q_bytes
    chunks = episodes // record_every
    # learner state, one call's snapshots out of the jitted learner, the host copy of the result
    out = {"q_tables": row * (2 + chunks_per_call(chunks))}
    # kept snapshots: the device list and its concatenation/host copy
    out["snapshots"] = 2 * row * chunks if keep_snapshots else 0
    return out


def estimate_memory(cfg: schema.Config, level_states: dict[int, int],
                    baseline_states: int | None) -> dict[str, float]:
    """Estimated GiB the run holds, by item, for the levels known so far and the baseline.

    Args:
      level_states: {level j: its states (exact, or the bound)}.
      baseline_states: the trained baseline's grid, or None when it is not trained.
    Returns:
      {"q_tables", "snapshots", "lift_tables", "neighbour_tables", "evaluation", "baseline",
      "runtime", "total"} in GiB.
    """
    ndim, seeds = len(cfg.airfoil.axes), cfg.num_seeds
    q_bytes = 4 if cfg.agent.q_dtype == "float32" else 8
    items = dict.fromkeys(("q_tables", "snapshots", "lift_tables", "neighbour_tables",
                           "evaluation", "baseline"), 0.0)
    for states in level_states.values():
        for k, v in _grid_bytes(states, ndim).items():
            items[k] += v
        if cfg.learner == "hierarchy":
            learner = _learner_bytes(states, ndim, seeds, cfg.agent.episodes_per_level,
                                     cfg.agent.record_every, q_bytes,
                                     states <= cfg.agent.snapshot_max_states)
            for k, v in learner.items():
                items[k] += v
    if cfg.learner == "hierarchy" and level_states:
        s_max, m = max(level_states.values()), len(level_states)
        # The composite agent's stacked hierarchy (int32 tables, masks) and Q stack, the Monte
        # Carlo pools; the ceiling's value iteration (float64 [S, A], ~4 arrays) per level.
        items["evaluation"] += m * s_max * (4 * 2 * ndim + 9 + seeds * 2 * ndim * q_bytes)
        if cfg.evaluation.ceiling_runs and s_max <= CEILING_MAX_STATES:
            items["evaluation"] += 4 * 8 * s_max * 2 * ndim + m * s_max * 2 * ndim * q_bytes
        items["evaluation"] += seeds * 5 * cfg.evaluation.runs * 5
    if baseline_states is not None:
        base = _grid_bytes(baseline_states, ndim)
        base.update(_learner_bytes(baseline_states, ndim, seeds, adapter.baseline_episodes(cfg),
                                   cfg.agent.record_every, q_bytes, cfg.baseline.save_snapshots))
        items["baseline"] = sum(base.values())
    out = {k: v / GIB for k, v in items.items()}
    largest = max([*level_states.values(), baseline_states or 0])
    out["runtime"] = RUNTIME_GIB + (2 * PANEL_WORKER_GIB if largest >= PANEL_WORKERS_FROM else 0)
    out["total"] = sum(out.values())
    return out


def _fmt_memory(est: dict[str, float]) -> str:
    big = sorted(((v, k) for k, v in est.items() if k != "total"), reverse=True)[:2]
    return (f"{est['total']:.4g} GiB (" + ", ".join(f"{k.replace('_', ' ')} {v:.3g}"
                                                    for v, k in big) + ")")


# ----------------------------------------------------------------------------- the guard
class SizeGuard:
    """`guard(LevelSize)` checks one level against the limits; raises ConfigError over one."""

    def __init__(self, cfg: schema.Config, available_gib: float | None = None):
        self.cfg = cfg
        self.max_states = cfg.limits.max_states_per_level
        self.memory = memory_limit(cfg, available_gib)
        self.sizes: dict[int, LevelSize] = {}
        self.baseline_states = _trained_baseline_states(cfg)

    def estimate(self) -> dict[str, float]:
        """The memory estimate over the levels known so far (GiB by item, and total)."""
        return estimate_memory(self.cfg, {j: s.states for j, s in self.sizes.items()},
                               self.baseline_states)

    def __call__(self, size: LevelSize) -> None:
        """Record level `size` (exact or bound) and check states and memory."""
        self.sizes[size.level] = size
        est = self.estimate()
        what = f"{_fmt_states(size.states)} states" if size.exact else (
            f"at most {_fmt_states(size.states)} states (Eqs. 2-11 over level "
            f"{size.level - 1}'s box "
            f"{fmt_box(size.lower, size.upper)}; its exact count needs level "
            f"{size.level - 1}'s pseudo-goals)")
        head = (f"level {size.level} of {self.cfg.discretization.M} "
                f"(h = {fmt_numbers(size.spacing)}): {what}, estimated memory {_fmt_memory(est)}")
        if size.states > self.max_states:
            raise SizeLimitError(
                f"{head}: over limits.max_states_per_level={self.max_states:,}; "
                f"{self._cap_advice(size)}raise the limit with limits.max_states_per_level=N "
                f"(memory limit {self.memory.gib:.3g} GiB: limits.max_memory_gib), or coarsen "
                f"discretization.h/g_f/M")
        self._check_memory(est, head, size)

    def _cap_advice(self, size: LevelSize) -> str:
        """How to cap a refined level whose goal set crosses its parent's box ('' otherwise).

        Without `discretization.area_cap` a refined level's box is the bounding box of its
        parent's pseudo-goals (`refine`); a goal set that runs from side to side of the parent's
        box (a bound over that box assumes it does) keeps all of it at the finer spacing, so
        only the cap shrinks the level.
        """
        if size.level < 2 or self.cfg.discretization.area_cap is not None:
            return ""
        parent = self.sizes.get(size.level - 1)
        crosses = not size.exact or parent is None or all(
            lo - plo <= h and phi - hi <= h for lo, hi, plo, phi, h in zip(
                size.lower, size.upper, parent.lower, parent.upper, size.spacing, strict=True))
        if not crosses:
            return ""
        how = "crosses its box" if size.exact else "may cross its box (the bound assumes so)"
        return (f"level {size.level - 1}'s goal set {how}, so cap each refined level with "
                f"discretization.area_cap=N (a patch of at most N states where "
                f"discretization.area_cost={self.cfg.discretization.area_cost} ranks the goals "
                f"cheapest); or ")

    def check_baseline(self) -> None:
        """The trained baseline's grid against the per-level states limit, and memory."""
        n = self.baseline_states
        if n is not None and n > self.max_states:
            raise SizeLimitError(
                f"single-resolution baseline (h = {fmt_numbers(_finest_spacing(self.cfg))}): "
                f"{n:,} states, estimated memory {_fmt_memory(self.estimate())}: over "
                f"limits.max_states_per_level={self.max_states:,}; raise it with "
                f"limits.max_states_per_level=N, or lower baseline.max_states (it is "
                f"{self.cfg.baseline.max_states:,}) to count the baseline without training it")

    def _check_memory(self, est, head: str, size: LevelSize | None = None) -> None:
        if est["total"] > self.memory.gib:
            advice = "" if size is None else self._cap_advice(size)
            raise SizeLimitError(
                f"{head}: over the memory limit {self.memory.gib:.4g} GiB "
                f"({self.memory.source}); {advice}raise the limit with "
                f"limits.max_memory_gib=GIB, or coarsen discretization.h/g_f/M")

    def report(self) -> dict:
        """The limits and the final estimate, for summary.json (full precision)."""
        return {"max_states_per_level": self.max_states, "max_memory_gib": self.memory.gib,
                "memory_limit_source": self.memory.source,
                "estimated_memory_gib": self.estimate(),
                "level_states": {str(j): s.states for j, s in sorted(self.sizes.items())}}


def _finest_spacing(cfg: schema.Config) -> tuple[float, ...]:
    return tuple(adapter.schedule(cfg).spacings[-1])


def _trained_baseline_states(cfg: schema.Config) -> int | None:
    """States of the baseline's grid when it will be trained (`single_resolution.trainable`)."""
    if not cfg.baseline.enabled:
        return None
    a = cfg.airfoil
    n = single_resolution_counts(a.lower, a.upper, _finest_spacing(cfg)).states
    return n if n <= cfg.baseline.max_states else None


def check_resolution(cfg: schema.Config) -> None:
    """Every level's spacing must be resolvable by float64 lattice indexing on the domain."""
    a, d = cfg.airfoil, cfg.discretization
    floor = min_spacing(a.lower, a.upper)
    spacings = adapter.schedule(cfg).spacings
    for j, h in enumerate(spacings, start=1):
        h = tuple(h)
        bad = [i for i, (v, f) in enumerate(zip(h, floor, strict=True)) if v < f]
        if not bad:
            continue
        n = states_bound(a.lower, a.upper, h)
        gib = estimate_memory(cfg, {j: n}, None)["total"]
        raise SizeLimitError(
            f"level {j} of {d.M} (h = {fmt_numbers(h)}): up to {_fmt_states(n)} states over the "
            f"domain, estimated memory up to {gib:.3g} GiB: spacing below the float64 lattice "
            f"resolution {floor[bad[0]]:.3g} on {a.axes[bad[0]]} (domain "
            f"{fmt_box(a.lower, a.upper)}); use discretization.M<={j - 1} at g_f={d.g_f:g}, "
            f"or raise discretization.g_f / h")


def check_start(cfg: schema.Config, available_gib: float | None = None) -> SizeGuard:
    """The checks possible before any work: resolution, level 1 exact, level 2's bound, baseline.

    Returns the guard that `adapter.build_levels` hands to the hierarchy builder.
    """
    check_resolution(cfg)
    guard = SizeGuard(cfg, available_gib)
    a, d = cfg.airfoil, cfg.discretization
    spacings = adapter.schedule(cfg).spacings
    h1 = tuple(float(v) for v in spacings[0])
    guard(LevelSize(1, h1, states_bound(a.lower, a.upper, h1), True, tuple(a.lower),
                    tuple(a.upper)))
    if d.M > 1:
        h2 = tuple(float(v) for v in spacings[1])
        guard(LevelSize(2, h2, states_bound(a.lower, a.upper, h2), False, tuple(a.lower),
                        tuple(a.upper)))
    guard.check_baseline()
    return guard


def check_dqn(cfg: schema.Config, available_gib: float | None = None,
              task: schema.ContinuousTaskConfig | None = None, group: str = "dqn") -> None:
    """A function-approximation experiment (`dqn`, `ppo`) before any work: float64 resolution,
    and the c_l table its continuous task reads (``<group>.cl_source=table``: the whole domain
    at ``<group>.table_spacing``, else the finest spacing h^M) against
    `limits.max_states_per_level` and the memory limit (its lift and neighbour tables)."""
    check_resolution(cfg)
    q = cfg.dqn if task is None else task
    if q.cl_source != "table":
        return
    a = cfg.airfoil
    h = tuple(q.table_spacing or _finest_spacing(cfg))
    n = states_bound(a.lower, a.upper, h)
    est = {k: v / 2**30 for k, v in _grid_bytes(n, len(a.axes)).items()}
    est["total"] = sum(est.values())
    head = (f"{group.upper()}'s c_l table ({group}.cl_source=table, h = "
            f"{fmt_numbers(h)} over {fmt_box(a.lower, a.upper)}): {_fmt_states(n)} states, "
            f"estimated memory {_fmt_memory(est)}")
    limit = cfg.limits.max_states_per_level
    if n > limit:
        raise SizeLimitError(
            f"{head}: over limits.max_states_per_level={limit:,}; raise it with "
            f"limits.max_states_per_level=N, use a coarser {group}.table_spacing with "
            f"{group}.cl_interpolation=cubic, or {group}.cl_source=solver (no table)")
    memory = memory_limit(cfg, available_gib)
    if est["total"] > memory.gib:
        raise SizeLimitError(
            f"{head}: over the memory limit {memory.gib:.4g} GiB ({memory.source}); raise it "
            f"with limits.max_memory_gib=GIB, or use {group}.cl_source=solver (no table)")

