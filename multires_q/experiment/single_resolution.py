"""The single-resolution baseline the paper only argues about, trained beside the levels.

It is the hierarchy builder with M = 1 on the finest spacing over the whole domain, with the
final goal band, trained and evaluated by the same code as a level (`training`). It does not
depend on the levels' results, so it runs on a second thread while they train: JAX releases
the GIL while it computes and XLA:CPU runs each of these programs on one core, so on two
cores the levels add little to the run's wall time. Its timings then overlap the levels'.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from multires_q.core.rng import Purpose, purpose_keys
from multires_q.drivers import training
from multires_q.drivers.training import LevelResult
from multires_q.experiment.provenance import result_config
from multires_q.learning.level_env import level_tables
from multires_q.settings import adapter, schema

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import numpy as np

    from multires_q.discretization.hierarchy import Level

log = logging.getLogger("multires_q")


class Background:
    """Run `fn(*args)` on a daemon thread (or inline); `result()` returns or re-raises."""

    def __init__(self, fn: Callable[..., Any], *args: Any, concurrent: bool = True):
        self._value = self._error = None
        if not concurrent:
            self._run(fn, args)
            self._thread = None
            return
        self._thread = threading.Thread(target=self._run, args=(fn, args), daemon=True,
                                        name=f"multires_q-{fn.__name__}")
        self._thread.start()

    def _run(self, fn, args):
        try:
            self._value = fn(*args)
        except BaseException as err:  # noqa: BLE001  re-raised in the caller's thread
            self._error = err

    def join(self) -> None:
        """Wait for the thread (its checkpoint is then on disk, whatever happened)."""
        if self._thread is not None:
            self._thread.join()

    def result(self) -> Any:
        """The function's return value, or its exception re-raised here."""
        self.join()
        if self._error is not None:
            raise self._error
        return self._value


def trainable(cfg: schema.Config, levels: Sequence[Level]) -> bool:
    """Whether the baseline's grid can be trained (else its size is only counted)."""
    skipped = adapter.baseline_skip_reason(cfg, levels)
    if skipped is not None and cfg.baseline.enabled:
        log.warning("single-resolution baseline not trained: %s (%s states, limit %s); "
                    "reporting its count only", skipped["reason"], f"{skipped['states']:,}",
                    "-" if skipped["limit"] is None else f"{skipped['limit']:,}")
    return skipped is None


def run(cfg: schema.Config, run_dir: Path, fingerprint: str, seeds: Sequence[int],
        levels: Sequence[Level], cl_fn: Callable[[np.ndarray], np.ndarray]) -> LevelResult:
    """Train and evaluate the single-resolution baseline (or load its checkpoint)."""
    path = training.checkpoint_path(run_dir, "single_resolution")
    result = training.load_checkpoint(path, fingerprint)
    if result is None:
        level = adapter.build_single_resolution(cfg, levels, cl_fn)
        tables = level_tables(level)
        settings = adapter.learner_settings(cfg, baseline=True)
        train_keys = purpose_keys(seeds, Purpose.BASELINE_TRAIN, 0)
        result = training.train_and_evaluate(
            tables, adapter.env_params(level.grid, cfg), settings.agent, settings.config,
            adapter.eval_settings(cfg), train_keys=train_keys,
            eval_keys=purpose_keys(seeds, Purpose.BASELINE_EVAL, 0),
            q_init=adapter.initial_q(tables, cfg), keep_snapshots=cfg.baseline.save_snapshots,
            progress=training.Progress("single resolution", cfg.progress, 1))
        training.save_checkpoint(path, result, fingerprint, result_config(cfg), train_keys)
    log.info("single resolution: final success %.3f after %d episodes",
             float(result.success[:, -1].mean()), int(result.episodes[-1]))
    return result


def start(cfg: schema.Config, run_dir: Path, fingerprint: str, seeds: Sequence[int],
          levels: Sequence[Level],
          cl_fn: Callable[[np.ndarray], np.ndarray]) -> Background | None:
    """Start the baseline (on a second thread when `baseline.concurrent`), or None if off."""
    if not trainable(cfg, levels):
        return None
    return Background(run, cfg, run_dir, fingerprint, seeds, levels, cl_fn,
                      concurrent=cfg.baseline.concurrent and cfg.learner == "hierarchy")
