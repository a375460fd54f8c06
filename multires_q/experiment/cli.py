"""Entry-point glue between Hydra and the pipeline: typed config, resume, clear one-line errors."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hydra.experimental.callback import Callback

from multires_q.core import interrupt
from multires_q.core.errors import ConfigError, WriteError
from multires_q.core.io import creatable_reason

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from omegaconf import DictConfig

    from multires_q.settings.schema import Config

log = logging.getLogger("multires_q")


def run_from_dictconfig(cfg: DictConfig, run_dir: Path) -> dict | None:
    """Validate `cfg`, pick the run directory (resume= wins) and run the experiment there.

    Bad input ends the process with a one-line `multires_q: error: ...` message and exit
    status 2, before any heavy work; nothing already in the run directory is touched.
    SIGINT and SIGTERM stop the run at its next safe point (`core.interrupt`) with one line
    (what was finished and kept, the command that resumes) and exit status 130 / 143. Under
    submitit, its pre-emption signal does the same and then hands the job back to submitit,
    which requeues it; the requeued job continues from the level checkpoints.
    """
    configure_process()
    if cfg.get("resume"):
        run_dir = Path(cfg.resume)
    with _stop_on_signals() as handover:
        try:
            doc = _run(cfg, run_dir)
        except ConfigError as err:
            print(f"multires_q: error: {err}", file=sys.stderr)
            raise SystemExit(2) from None
        except WriteError as err:  # out of space: the files written so far are complete
            print(f"multires_q: error: {err.strerror}", file=sys.stderr)
            raise SystemExit(1) from None
        except interrupt.Interrupted as stop:
            _stopped(stop, run_dir, handover)
        signum = interrupt.requested()
        if signum is not None and signum not in handover:  # asked to stop as the job ended:
            print(f"multires_q: {interrupt.signal_name(signum)}: stopped after this job was "
                  f"complete ({run_dir / 'summary.json'})", file=sys.stderr)
            raise SystemExit(128 + signum)  # a multirun stops here too
    return doc


def _run(cfg: DictConfig, run_dir: Path) -> dict | None:
    """The job in `run_dir` (the `resume=` directory when one is given)."""
    from multires_q.settings.validation import from_dictconfig

    typed = from_dictconfig(cfg)
    run_pipeline = pipeline(typed.learner)
    if typed.resume and not run_dir.is_dir():
        raise ConfigError(f"resume: directory {str(run_dir)!r} does not exist")
    check_directories(typed, run_dir)
    summary_path = run_dir / "summary.json"
    if _is_complete(summary_path, typed):
        log.info("job already complete, skipping: %s", summary_path)
        print(f"multires_q: {summary_path} is complete; skipping this job")
        return json.loads(summary_path.read_text())
    enable_compilation_cache(typed.compile_cache_dir)
    return run_pipeline(typed, run_dir)


def _hierarchy(cfg: Config, run_dir: Path) -> dict:
    """The paper's procedure; with `operational.goals`, one hierarchy per goal of the sequence.

    A goal sequence is not a learner of its own: it learns the same hierarchy (once per goal)
    and differs in what the operational stage flies, so it is the operational setting.
    """
    if cfg.operational.goals is not None:
        from multires_q.experiment.sequence import run_goal_sequence

        return run_goal_sequence(cfg, run_dir)
    from multires_q.experiment.pipeline import run_experiment

    return run_experiment(cfg, run_dir)


def _single_resolution(cfg: Config, run_dir: Path) -> dict:
    """The single-resolution baseline alone (the pipeline without the levels' learning)."""
    from multires_q.experiment.pipeline import run_experiment

    return run_experiment(cfg, run_dir)


def _dqn(cfg: Config, run_dir: Path) -> dict:
    """DQN on the continuous-shape task."""
    from multires_q.experiment.function_approximation import run_dqn_experiment

    return run_dqn_experiment(cfg, run_dir)


def _ppo(cfg: Config, run_dir: Path) -> dict:
    """PPO on the continuous-shape task."""
    from multires_q.experiment.function_approximation import run_ppo_experiment

    return run_ppo_experiment(cfg, run_dir)


# `learner` -> the pipeline that trains it and writes the run directory. A new learner is one
# entry here, its settings a dataclass in `settings.schema` (the pipelines import lazily: the
# command line pays only for the one it runs).
PIPELINES: dict[str, Callable[[Config, Path], dict]] = {
    "hierarchy": _hierarchy, "single_resolution": _single_resolution, "dqn": _dqn, "ppo": _ppo}


def pipeline(learner: str) -> Callable[[Config, Path], dict]:
    """The pipeline of `learner`; an unknown one is a ConfigError naming the setting."""
    if learner not in PIPELINES:
        raise ConfigError(f"learner must be one of {tuple(PIPELINES)}, got {learner!r}")
    return PIPELINES[learner]


def check_directories(cfg, run_dir: Path) -> None:
    """Fail before any work, naming the setting and the path, if a folder the run writes to
    cannot be created or written."""
    from multires_q.core import trust

    reason = creatable_reason(run_dir)
    if reason is not None:
        raise ConfigError(f"the run directory {str(run_dir)!r} cannot be used: {reason}")
    caches = []
    if cfg.panel.use_cache and cfg.panel.cache_dir:
        caches.append(("panel.cache_dir", Path(cfg.panel.cache_dir)))
    if cfg.compile_cache_dir:
        caches.append(("compile_cache_dir", Path(cfg.compile_cache_dir)))
    for setting, folder in caches:  # made now (private, as they would be), which tells for sure
        reason = creatable_reason(folder)
        if reason is None:
            try:
                trust.private_dir(folder)
            except OSError as err:
                reason = f"{err.strerror or err} ({err.filename or folder})"
        if reason is not None:
            raise ConfigError(f"{setting} {str(folder)!r} cannot be used: {reason}")


class OutputDirCheck(Callback):
    """Hydra callback: Hydra's own output folder (`hydra.run.dir`, `hydra.sweep.dir`) checked
    before Hydra makes it, so a bad path is one line, not Hydra's traceback."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Before a single run: `hydra.run.dir`."""
        _check_hydra_dir(config, "hydra.run.dir")

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        """Before a multirun: `hydra.sweep.dir`."""
        _check_hydra_dir(config, "hydra.sweep.dir")


def _check_hydra_dir(config: DictConfig, key: str) -> None:
    from omegaconf import OmegaConf

    folder = Path(str(OmegaConf.select(config, key)))
    reason = creatable_reason(folder)
    if reason is not None:
        print(f"multires_q: error: {key}={folder} cannot be used: {reason}", file=sys.stderr)
        raise SystemExit(2)


@contextlib.contextmanager
def _stop_on_signals() -> Iterator[dict[int, Callable]]:
    """`interrupt.stop_on_signals` for the command line, aware of submitit.

    Yields {signal: submitit's handler} for the signals to hand back to submitit once the run
    has stopped. In a submitit job, its pre-emption signal (USR2 by default) is one of ours, and
    SIGTERM stays submitit's (it ignores it: SLURM sends SIGTERM before USR2 on pre-emption).
    """
    import signal

    handover: dict[int, Callable] = {}
    signals = [signal.SIGINT, signal.SIGTERM]
    if os.environ.get("SUBMITIT_EXECUTOR"):
        from submitit import JobEnvironment

        usr = JobEnvironment._usr_sig()  # noqa: SLF001  submitit's own choice of signal
        previous = signal.getsignal(usr)
        if callable(previous):
            handover[usr] = previous
            signals = [signal.SIGINT, usr]
    with interrupt.stop_on_signals(tuple(signals)):
        yield handover


def _stopped(stop: interrupt.Interrupted, run_dir: Path,
             handover: dict[int, Callable]) -> None:
    """The one line of a stopped run, then exit 128 + signal (or submitit's requeue)."""
    kept = sorted(p.stem for p in (run_dir / "checkpoints").glob("[!.]*.npz"))
    name = interrupt.signal_name(stop.signum)
    where = run_dir / "checkpoints"
    line = (f"multires_q: {name}: stopped during {stop.phase}; "
            + (f"kept the checkpoints of {', '.join(kept)} in {where}" if kept else
               f"nothing finished yet in {run_dir}"))
    if stop.signum in handover:  # submitit checkpoints the job and requeues it
        print(f"{line}; submitit requeues this job, which resumes from them",
              file=sys.stderr, flush=True)
        handover[stop.signum](stop.signum, None)
    print(f"{line}; resume: {resume_command(run_dir)}", file=sys.stderr, flush=True)
    raise SystemExit(128 + stop.signum)


def resume_command(run_dir: Path) -> str:
    """The command that continues this run: the same command line, pinned to its directory."""
    import shlex

    args = sys.argv[1:]
    multirun = False
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hydra_cfg = HydraConfig.get()
        multirun = hydra_cfg.mode == RunMode.MULTIRUN
        sweep_dir = Path(hydra_cfg.sweep.dir).resolve()
    except (ImportError, ValueError):  # not under Hydra
        pass
    pinned = ("hydra.sweep.dir=",) if multirun else ("hydra.run.dir=", "resume=")
    if not any(a.startswith(pinned) for a in args):
        args = [*args, f"hydra.sweep.dir={sweep_dir}" if multirun else
                f"hydra.run.dir={Path(run_dir).resolve()}"]
    return " ".join(shlex.quote(a) for a in ["python", sys.argv[0], *args])


def configure_process() -> None:
    """Set up this process as the command line's own: what the library never does for its importer.

    Float64 everywhere (a run computes as the golden run pins it), figures to files (Agg), and
    the loop kernels, before the first computation starts the XLA backend.
    """
    import jax
    import matplotlib

    from multires_q.xla.kernels import enable_loop_kernels

    jax.config.update("jax_enable_x64", True)
    matplotlib.use("Agg")
    enable_loop_kernels()


def _is_complete(summary_path: Path, cfg) -> bool:
    """True if the summary exists, parses, is marked complete and was made by the same config."""
    from multires_q.experiment.provenance import config_fingerprint

    if not summary_path.is_file():
        return False
    try:
        data = json.loads(summary_path.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return bool(data.get("complete")) and data.get("config_fingerprint") == config_fingerprint(cfg)


def enable_compilation_cache(path: str | None) -> None:
    """Persist XLA executables across runs (a warm rerun then skips most compile time), and
    the traced-and-compiled programs of `multires_q.xla.aot` in its `executables/` folder, for
    the rest of this process (`xla.compile_cache.enable`: private folders only)."""
    from multires_q.xla import compile_cache

    compile_cache.enable(path)
