"""Each finished job's numbers in MLflow or TensorBoard (`tracker=mlflow`, `tracker=tensorboard`).

A tracker mirrors the run directory, which stays the record: `TrackerCallback` (a Hydra
callback, configured in `configs/config.yaml`) logs a job when it ends, from its summary.json,
so nothing in the pipeline calls it and a run computes exactly as it does untracked.

Logging at job end, not level by level, keeps a resumed job exact. A job rerun in its
directory after an interruption continues from its level checkpoints and ends like any other;
its MLflow run is found again by the `multires_q.run_key` tag (the run directory and the config
fingerprint) and only what is missing is logged: params not yet there, metric steps not yet
recorded, the artifacts, and last the `multires_q.logged` tag, after which a rerun (or a
complete job the sweep skips) logs nothing. TensorBoard's event files are written into a
temporary folder that is renamed to `<run dir>/tensorboard/` once whole.

A multirun is one MLflow experiment with one run per job, tagged with the job's overrides. The
parent process creates the SQLite schema and the experiment when the multirun starts, so
parallel jobs (joblib) only add runs; a job that finds no experiment creates it, and one that
loses that race uses the winner's. mlflow and tensorboard are imported only when used.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from multires_q.reporting import hydra_job
from multires_q.reporting.scalars import Series, flat_params, summary_scalars
from multires_q.settings import schema

if TYPE_CHECKING:
    from omegaconf import DictConfig

log = logging.getLogger("multires_q")

RUN_KEY, LOGGED = "multires_q.run_key", "multires_q.logged"
ARTIFACT_FOLDER = "mlartifacts"  # beside mlflow.db; holds copies of summary.json
ARTIFACTS = ("summary.json", "table4.md", "*.png")  # of the run directory
HYDRA_FILES = ("config.yaml", "overrides.yaml", "hydra.yaml")  # of Hydra's .hydra/ folder


def tracker_settings(config: DictConfig) -> schema.TrackerConfig:
    """The typed `tracker` settings of a composed config (defaults where it has none)."""
    from omegaconf import OmegaConf

    node = config.get("tracker")
    return schema.TrackerConfig(**(OmegaConf.to_container(node) if node is not None else {}))


def store_location(settings: schema.TrackerConfig, *, root: Path) -> tuple[str, str | None]:
    """(tracking URI, artifact location): `tracker.uri` as given, else SQLite in `root`.

    `root` is the sweep directory for a multirun and `<launch dir>/outputs` for a single run;
    the artifacts go to `root/mlartifacts/`, beside the database, never to ./mlruns.
    """
    if settings.uri:
        return settings.uri, None
    root = Path(root).resolve()
    return f"sqlite:///{root / 'mlflow.db'}", (root / ARTIFACT_FOLDER).as_uri()


def store_root(config: DictConfig) -> Path:
    """Where a job's SQLite store lives by default: its sweep directory, or outputs/."""
    if hydra_job.is_multirun(config):
        return hydra_job.sweep_dir(config)
    return hydra_job.launch_dir(config) / "outputs"


def run_key(run_dir: Path, fingerprint: str) -> str:
    """The tag value that finds a job's MLflow run again: its directory and its config."""
    return hashlib.sha256(f"{Path(run_dir).resolve()}|{fingerprint}".encode()).hexdigest()[:16]


def mlflow_experiment(uri: str, name: str, artifact_location: str | None):
    """(MlflowClient, experiment id), creating the store's schema and the experiment if new."""
    from mlflow import MlflowClient

    if uri.startswith("sqlite:///"):
        Path(uri.removeprefix("sqlite:///")).parent.mkdir(parents=True, exist_ok=True)
    client = MlflowClient(uri)
    for attempt in range(3):
        # A second process creating the same schema or experiment at the same moment fails
        # with whichever error its store raises (MlflowException, SQLAlchemy's
        # OperationalError...); by the next attempt the winner's is there to find.
        try:
            found = client.get_experiment_by_name(name)
            if found is not None:
                return client, found.experiment_id
            return client, client.create_experiment(name, artifact_location=artifact_location)
        except Exception:
            if attempt == 2:
                raise
            time.sleep(0.5 * (attempt + 1))
    raise AssertionError("unreachable")


def param_limit() -> int:
    """The longest param value this MLflow accepts (6000 characters now, 500 in older ones)."""
    from mlflow.utils import validation

    return int(getattr(validation, "MAX_PARAM_VAL_LENGTH", 500))


def log_mlflow(client, experiment_id: str, *, key: str, scalars: Series, params: dict[str, str],
               tags: dict[str, str], artifacts: list[tuple[Path, str | None]],
               run_name: str) -> tuple[str, bool]:
    """Log one job into its run (found by `key`, else created); return (run id, logged now)."""
    from mlflow.entities import Metric, Param

    found = client.search_runs([experiment_id], f"tags.`{RUN_KEY}` = '{key}'", max_results=1)
    if found and found[0].data.tags.get(LOGGED):
        return found[0].info.run_id, False
    run = found[0] if found else client.create_run(
        experiment_id, tags={RUN_KEY: key, **tags}, run_name=run_name)
    run_id, now_ms = run.info.run_id, int(time.time() * 1000)
    new_params = [Param(k, v) for k, v in params.items() if k not in run.data.params]
    metrics = []
    for tag, points in scalars.items():
        done = ({m.step for m in client.get_metric_history(run_id, tag)}
                if tag in run.data.metrics else set())
        metrics += [Metric(tag, value, now_ms, step) for step, value in points
                    if step not in done]
    for i in range(0, len(new_params), 100):  # MLflow's batch limits: 100 params ...
        client.log_batch(run_id, params=new_params[i:i + 100])
    for i in range(0, len(metrics), 1000):  # ... and 1000 metrics per call
        client.log_batch(run_id, metrics=metrics[i:i + 1000])
    for path, folder in artifacts:
        client.log_artifact(run_id, str(path), folder)
    client.set_tag(run_id, LOGGED, "true")
    client.set_terminated(run_id, "FINISHED")
    return run_id, True


def write_tensorboard(run_dir: Path, scalars: Series) -> bool:
    """Write `run_dir/tensorboard/` (event files) unless it is there; True if written now."""
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.compat.proto.summary_pb2 import Summary
    from tensorboard.summary.writer.event_file_writer import EventFileWriter

    final, partial = run_dir / "tensorboard", run_dir / "tensorboard.partial"
    if final.is_dir():  # renamed into place whole, so complete
        return False
    shutil.rmtree(partial, ignore_errors=True)  # a killed write's remains
    writer, now = EventFileWriter(str(partial)), time.time()
    for tag, points in scalars.items():
        for step, value in points:
            writer.add_event(Event(wall_time=now, step=step, summary=Summary(
                value=[Summary.Value(tag=tag, simple_value=value)])))
    writer.close()
    os.replace(partial, final)
    return True


def job_tags(config: DictConfig, run_dir: Path, fingerprint: str) -> dict[str, str]:
    """The run's tags: its overrides (whole, as a directory name, and one tag per key)."""
    overrides = [str(o) for o in config.hydra.overrides.task]
    tags = {"hydra.overrides.task": ",".join(overrides),
            "hydra.override_dirname": str(config.hydra.job.get("override_dirname") or ""),
            "multires_q.run_dir": str(run_dir), "multires_q.fingerprint": fingerprint}
    if hydra_job.is_multirun(config):
        tags["hydra.job.num"] = str(config.hydra.job.num)
    for item in overrides:
        k, _, v = item.partition("=")
        tags[f"override.{k.lstrip('+~')}"] = v
    return tags


def job_artifacts(config: DictConfig, run_dir: Path) -> list[tuple[Path, str | None]]:
    """(file, artifact folder) for the run's figures, summary and Hydra's config files."""
    files = [(p, None) for pattern in ARTIFACTS for p in sorted(run_dir.glob(pattern))]
    if config.hydra.get("output_subdir"):
        hydra_dir = Path(config.hydra.runtime.output_dir) / str(config.hydra.output_subdir)
        files += [(hydra_dir / n, "hydra") for n in HYDRA_FILES if (hydra_dir / n).is_file()]
    return files


def track_job(config: DictConfig, task_config: DictConfig) -> None:
    """Log the finished job of `config` (its composed config, with `hydra`) to its tracker."""
    from omegaconf import OmegaConf

    settings = tracker_settings(config)
    run_dir = hydra_job.run_dir(config)
    summary = hydra_job.read_summary(run_dir)
    if summary is None:
        log.warning("tracker: no complete summary.json in %s; nothing logged", run_dir)
        return
    scalars = summary_scalars(summary)
    if settings.kind == "tensorboard":
        if write_tensorboard(run_dir, scalars):
            log.info("tracker: %d series written to %s", len(scalars), run_dir / "tensorboard")
        return
    uri, artifacts = store_location(settings, root=store_root(config))
    client, experiment_id = mlflow_experiment(uri, settings.experiment or str(config.name),
                                              artifacts)
    fingerprint = str(summary.get("config_fingerprint"))
    run_id, logged = log_mlflow(
        client, experiment_id, key=run_key(run_dir, fingerprint), scalars=scalars,
        params=flat_params(OmegaConf.to_container(task_config, resolve=True), param_limit()),
        tags=job_tags(config, run_dir, fingerprint), artifacts=job_artifacts(config, run_dir),
        run_name=hydra_job.label(config) if hydra_job.is_multirun(config) else run_dir.name)
    log.info("tracker: MLflow run %s %s (%s)", run_id,
             "logged" if logged else "was already logged", uri)


try:  # the callback is only needed when Hydra is present (it always is for experiments)
    from hydra.core.utils import JobStatus
    from hydra.experimental.callback import Callback

    class TrackerCallback(Callback):
        """Hydra callback: the MLflow experiment at multirun start, each job at its end."""

        def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
            settings = tracker_settings(config)
            if settings.kind == "mlflow":  # the schema and experiment, once, in the parent
                uri, artifacts = store_location(settings, root=store_root(config))
                mlflow_experiment(uri, settings.experiment or str(config.name), artifacts)

        def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
            if (tracker_settings(config).kind != "none"
                    and job_return.status == JobStatus.COMPLETED):
                track_job(config, job_return.cfg)

except ImportError:  # pragma: no cover
    pass
