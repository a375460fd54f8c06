"""The one host driver of the learner: chunk loop, Monte Carlo evaluation, checkpoints.

`train_level` runs the jitted `qlearning.train_chunks` a few chunks per call (shapes and
loop bounds fixed per level, so results never depend on how the level is cut into calls),
checks that Q stays finite and hands every call's output to a callback. `train_and_evaluate`
is that loop with the paper's Fig. 6 measurement in the callback: the Monte Carlo success
of every snapshot, for every seed. Finished levels are checkpointed atomically
(`save_checkpoint` / `load_checkpoint`), so a rerun continues from the last finished level.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

from multires_q.core import interrupt, rng
from multires_q.core.errors import ConfigError, one_line
from multires_q.core.io import save_npz
from multires_q.learning import evaluate, qlearning
from multires_q.learning.learner import ChunkStats
from multires_q.learning.level_env import EnvParams, LevelTables, pad_tables
from multires_q.xla import kernels

if TYPE_CHECKING:
    from jax.sharding import NamedSharding

log = logging.getLogger("multires_q")

_Tree = TypeVar("_Tree")  # any pytree


class LevelRun(NamedTuple):
    """What `train_level` returns: the final learners, the snapshots and the chunk statistics."""

    state: qlearning.LearnerState  # leaves [seeds, ...]
    q: np.ndarray | None  # [seeds, R, S, A] snapshot after every chunk (None if not kept)
    stats: ChunkStats  # leaves [seeds, R] (NumPy)
    learn_s: float  # seconds inside the jitted learner calls


@dataclass
class LevelResult:
    """Host-side result of training + evaluating one grid (all seeds)."""

    q_final: np.ndarray  # [seeds, S, A]
    snapshots: np.ndarray | None  # [seeds, R, S, A]
    episodes: np.ndarray  # [R] completed episodes at each snapshot
    success: np.ndarray  # [seeds, R] Monte Carlo success of each snapshot
    env_steps: int  # environment transitions, all seeds
    learn_s: float
    eval_s: float
    chunk_steps: np.ndarray  # [seeds, R] environment transitions of each learner per chunk
    # Loaded from a checkpoint: learn_s and eval_s are then the seconds of the process that
    # trained it, not of this one (`run_summary.timings` keeps the two apart).
    resumed: bool = False

    def arrays(self) -> dict:
        """The result as named arrays (what a checkpoint stores)."""
        out = {"q_final": self.q_final, "episodes": self.episodes, "success": self.success,
               "chunk_steps": self.chunk_steps,
               "env_steps": np.int64(self.env_steps), "learn_s": np.float64(self.learn_s),
               "eval_s": np.float64(self.eval_s)}
        if self.snapshots is not None:
            out["snapshots"] = self.snapshots
        return out

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], resumed: bool = False) -> LevelResult:
        """Inverse of `arrays`."""
        return cls(q_final=d["q_final"], snapshots=d["snapshots"] if "snapshots" in d else None,
                   episodes=d["episodes"], success=d["success"], env_steps=int(d["env_steps"]),
                   learn_s=float(d["learn_s"]), eval_s=float(d["eval_s"]),
                   chunk_steps=d["chunk_steps"], resumed=resumed)


class EvalSettings(NamedTuple):
    """The Monte Carlo test of every snapshot (the paper's Sec. VI-B)."""

    runs: int
    random_action_prob: float


class Progress(NamedTuple):
    """A tqdm bar for one level (disabled: no output)."""

    desc: str = ""
    enabled: bool = False
    position: int = 0


# ----------------------------------------------------------------------------- devices
def seed_sharding(num_seeds: int) -> NamedSharding | None:
    """NamedSharding of a leading seed axis over all local devices (None on one device).

    The seed axis of every learner array is split across devices, so a multi-GPU node (or
    `XLA_FLAGS=--xla_force_host_platform_device_count=2` on a CPU) is used without code
    changes; a seed count that the device count does not divide uses the largest divisor.
    """
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.local_devices()
    n = max(d for d in range(1, len(devices) + 1) if num_seeds % d == 0)
    if n == 1:
        return None
    mesh = Mesh(np.asarray(devices[:n]), ("seeds",))
    return NamedSharding(mesh, PartitionSpec("seeds"))


def shard_seeds(tree: _Tree) -> _Tree:
    """Place every leaf of `tree` (leading axis = seeds) sharded over the local devices."""
    leaves = jax.tree.leaves(tree)
    sharding = seed_sharding(leaves[0].shape[0]) if leaves else None
    if sharding is None:
        return tree
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)


# Learners whose one-seed chunk loop gives the same bits as a loop kernel as it does as a
# thunk graph (tests/test_kernels.py). expected_sarsa's expectation over the actions rounded
# differently inside a kernel (it no longer does in that test, but nothing pins it), so it
# stays batched.
KERNEL_EXACT_ALGORITHMS = ("q_learning", "sarsa", "double_q")


def per_seed_calls(cfg: qlearning.LearnerConfig) -> bool:
    """Train the seeds one per call (each a loop kernel) rather than vmapped in one call.

    Only for one environment per seed (its TD update is then a dynamic-update-slice; a
    batched update, like the vmapped seeds' one, is a scatter, which keeps the chunk loop a
    thunk graph) and only where `kernels.loop_kernels()` holds: a step then costs about
    0.13 us instead of about 7 us. Seed i of a batch equals a batch of one: same bits.
    """
    return (cfg.num_envs == 1 and cfg.algorithm in KERNEL_EXACT_ALGORITHMS
            and kernels.loop_kernels())


# Levels up to this many vertices are padded to the largest of them (`shared_size`), so they
# share one compiled learner and one compiled test: tracing and lowering the learner costs
# about 0.5-1 s per distinct shape. Above it the padded snapshots would cost more than that.
SHARED_COMPILE_MAX_STATES = 50_000


def shared_size(sizes: Sequence[int]) -> int | None:
    """The vertex count the levels of `sizes` are padded to (`train_and_evaluate`'s
    `pad_states`): the largest size <= SHARED_COMPILE_MAX_STATES (None if there is none)."""
    small = [int(n) for n in sizes if n <= SHARED_COMPILE_MAX_STATES]
    return max(small) if small else None


def chunks_per_call(n_chunks: int, target: int = 5) -> int:
    """Largest divisor of n_chunks <= target: fixed per level, so results never depend on it."""
    return max(d for d in range(1, min(target, n_chunks) + 1) if n_chunks % d == 0)


# ----------------------------------------------------------------------------- driver
def train_level(
    keys: jax.Array | Sequence[int],
    tables: LevelTables,
    env_params: EnvParams,
    agent_params: qlearning.AgentParams,
    cfg: qlearning.LearnerConfig,
    *,
    q_init: jax.Array | None = None,
    per_call: int | None = None,
    keep_snapshots: bool = True,
    on_call: Callable[[int, qlearning.ChunkOutput], None] | None = None,
) -> LevelRun:
    """Train a level for all `cfg.num_chunks` chunks, `per_call` chunks per jitted call.

    Args:
      keys: typed keys [seeds] (or int seeds); tables, env_params, agent_params, cfg: as for
        `qlearning.train_chunks`; q_init: optional initial Q, [S, A] or [seeds, S, A].
      per_call: chunks per call (None: `chunks_per_call(num_chunks)`); a remainder call with
        fewer chunks compiles once more.
      keep_snapshots: keep every snapshot (R x seeds x S x A floats) in the result.
      on_call: `on_call(call_index, out)` on the host after every call (evaluation, progress);
        `out.q` is [seeds, k, S, A], or with one learner per call (`per_seed_calls`) the list
        of each seed's [1, k, S, A].

    Returns:
      LevelRun. Raises FloatingPointError if Q becomes non-finite.
    """
    total = cfg.num_chunks
    per_call = chunks_per_call(total) if per_call is None else int(per_call)
    if per_call < 1:
        raise ConfigError(f"per_call must be >= 1, got {per_call!r}")
    if per_seed_calls(cfg):  # one learner per call: a list of batches of one
        if not (isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)):
            keys = rng.seed_keys(list(keys))
        seeded = q_init is not None and jnp.ndim(q_init) == 3  # [seeds, S, A]
        states = [qlearning.init_learner(keys[i:i + 1], tables, env_params, cfg,
                                         q_init[i:i + 1] if seeded else q_init)
                  for i in range(keys.shape[0])]
    else:
        states = [shard_seeds(qlearning.init_learner(keys, tables, env_params, cfg, q_init))]
    snaps, stats, learn_s, done, call = [], [], 0.0, 0, 0
    while done < total:
        interrupt.check()  # a safe point: only this call's chunks would be lost
        k = min(per_call, total - done)
        t0 = time.perf_counter()
        parts = [qlearning.train_chunks(s, tables, env_params, agent_params, cfg, k)
                 for s in states]  # dispatched asynchronously: the seeds' calls may overlap
        states = [p[0] for p in parts]
        jax.block_until_ready([p[1].q for p in parts])
        learn_s += time.perf_counter() - t0
        done += k
        out = _join_seeds([p[1] for p in parts])
        if not bool(np.all(out.stats.finite)):
            raise FloatingPointError(
                f"Q became non-finite by chunk {done} of {total} "
                f"(episode {done * cfg.record_every})")
        if on_call is not None:
            on_call(call, out)
        stats.append(out.stats)
        if keep_snapshots:
            snaps.append(out.q if len(parts) == 1 else
                         np.concatenate(jax.device_get(out.q), axis=0))
        call += 1
    cat = lambda *xs: np.concatenate(jax.device_get(xs), axis=1)  # noqa: E731  on the host
    state = states[0] if len(states) == 1 else jax.tree.map(
        lambda *xs: jnp.concatenate(xs, axis=0), *states)
    return LevelRun(state, cat(*snaps) if snaps else None, jax.tree.map(cat, *stats), learn_s)


def _join_seeds(outputs: list[qlearning.ChunkOutput]) -> qlearning.ChunkOutput:
    """The seeds' outputs of one call: statistics joined on the host along the seed axis, q
    left as the list of per-seed snapshots [1, k, S, A] (one output: itself).

    NumPy, not jnp: the join is pure data movement, and a jnp concatenate compiles a program
    for every leaf shape of every level. The snapshots are not joined here: a copy of all
    seeds' snapshots of a 4.5-million-state level is 1.8 GB more at the peak.
    """
    if len(outputs) == 1:
        return outputs[0]
    stats = jax.tree.map(lambda *xs: np.concatenate(jax.device_get(xs), axis=0),
                         *[o.stats for o in outputs])
    return qlearning.ChunkOutput(q=[o.q for o in outputs], stats=stats)


def train_and_evaluate(
    tables: LevelTables,
    env_params: EnvParams,
    agent_params: qlearning.AgentParams,
    cfg: qlearning.LearnerConfig,
    evaluation: EvalSettings,
    *,
    train_keys: jax.Array,
    eval_keys: jax.Array,
    q_init: jax.Array | None = None,
    keep_snapshots: bool = True,
    progress: Progress | None = None,
    pad_states: int | None = None,
) -> LevelResult:
    """Train one learner per key on one grid and Monte Carlo evaluate every snapshot.

    The snapshots of the `c`-th call are evaluated with `rng.chunk_keys(eval_keys, c)`.
    `pad_states`: learn and test on the level padded to this many vertices (`level_env.pad_tables`:
    no run reaches a padding vertex, so every number is the same), so that levels of
    different sizes share one compiled learner and one compiled test; the result holds the
    real vertices only.

    Args:
      train_keys, eval_keys: typed PRNG keys [seeds]; q_init: optional initial Q, [S, A] or
        [seeds, S, A]; the others as for `train_level`.
    """
    from tqdm import tqdm

    size = tables.goal.shape[0]
    if pad_states is not None and pad_states > size:
        tables = pad_tables(tables, pad_states)
        if q_init is not None:  # [S, A] or [seeds, S, A]; padding rows are never read
            q_init = jnp.asarray(q_init)
            q_init = jnp.pad(q_init, [(0, 0)] * (q_init.ndim - 2) + [(0, pad_states - size),
                                                                      (0, 0)])
    progress = progress or Progress()
    eval_keys = shard_seeds(eval_keys)
    success: list[np.ndarray] = []
    eval_s = 0.0
    bar = tqdm(total=cfg.episodes, desc=progress.desc, disable=not progress.enabled,
               leave=False, unit="ep", dynamic_ncols=True, position=progress.position)

    def evaluate_call(call: int, out: qlearning.ChunkOutput) -> None:
        nonlocal eval_s
        t0 = time.perf_counter()
        keys = rng.chunk_keys(eval_keys, call)
        # One test per seed's snapshots where they come per seed: seed i's runs are drawn
        # from keys[i] only, so the rates are those of one call over all seeds.
        parts = [(keys, out.q)] if not isinstance(out.q, list) else [
            (keys[i:i + 1], q) for i, q in enumerate(out.q)]
        # All dispatched before any is read, so the seeds' tests run side by side.
        rates = [evaluate.success_rate(k, tables, q, env_params, runs=evaluation.runs,
                                       random_action_prob=evaluation.random_action_prob)
                 for k, q in parts]
        rate = np.concatenate([np.asarray(r) for r in rates])
        eval_s += time.perf_counter() - t0
        success.append(rate)
        bar.update(parts[0][1].shape[1] * cfg.record_every)
        bar.set_postfix(success=f"{rate[:, -1].mean():.3f}")

    run = train_level(train_keys, tables, env_params, agent_params, cfg, q_init=q_init,
                      keep_snapshots=keep_snapshots, on_call=evaluate_call)
    bar.close()
    chunk_steps = np.asarray(run.stats.steps, dtype=np.int64)
    return LevelResult(
        q_final=np.ascontiguousarray(np.asarray(qlearning.policy_q(run.state))[..., :size, :]),
        snapshots=None if run.q is None else np.ascontiguousarray(run.q[..., :size, :]),
        episodes=np.asarray(run.stats.episodes[0]), success=np.concatenate(success, axis=1),
        env_steps=int(chunk_steps.sum()), learn_s=run.learn_s, eval_s=eval_s,
        chunk_steps=chunk_steps)


# ----------------------------------------------------------------------------- checkpoints
def checkpoint_path(run_dir: Path, name: str) -> Path:
    """Where the checkpoint `name` (e.g. `level_1`, `single_resolution`) of a run lives."""
    return Path(run_dir) / "checkpoints" / f"{name}.npz"


def load_checkpoint(path: Path, fingerprint: str) -> LevelResult | None:
    """A finished level's result, or None if absent; a corrupt file is reported and ignored."""
    if not path.is_file():
        return None
    try:
        # Opened here: np.load leaves its own handle open when a truncated zip fails to parse.
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as d:
            if str(d["fingerprint"]) != fingerprint:
                raise ConfigError(f"checkpoint {path} was made with a different config")
            return LevelResult.from_arrays({k: d[k] for k in d.files}, resumed=True)
    except ConfigError:
        raise
    except Exception as err:  # truncated/corrupt: recompute, never use
        log.warning("checkpoint %s is unreadable (%s); retraining %s", path, one_line(err),
                    path.stem)
        return None


def save_checkpoint(path: Path, result: LevelResult, fingerprint: str, config: dict,
                    keys: jax.Array) -> None:
    """Write a finished level atomically, with the config and the keys that made it.

    Args:
      keys: the typed PRNG keys [seeds] that trained it (stored as their key data).
    """
    save_npz(path, fingerprint=np.str_(fingerprint),
             config_json=np.str_(json.dumps(config, sort_keys=True)),
             key_data=np.asarray(jax.random.key_data(keys)), **result.arrays())
