"""A line per finished job of a multirun: how many are done, its result, the time left.

`SweepProgressCallback` (a Hydra callback, configured in `configs/config.yaml`): when the
multirun starts, the parent writes its start time and job count to `<sweep dir>/progress.jsonl`;
each job, in whatever process ran it (a joblib worker, say), appends one line there when it ends
and prints, for example

    multires_q: sweep 3/8 done (discretization.M=3: composite success 0.991); about 2 min 10 s left

A line is one O_APPEND write, which POSIX makes atomic for lines this short, and a job's count
is its line's place in the file, so two jobs ending together never print the same count. A job
skipped because it was already complete counts as done. The time left takes the jobs that ran
as typical: their mean time, per wave of jobs the launcher runs at once (joblib's `n_jobs`),
less the time gone. A restarted sweep starts a new file.
"""

from __future__ import annotations

import json
import math
import os
import time
import uuid
from typing import TYPE_CHECKING, Any

from multires_q.core.io import write_text
from multires_q.reporting import hydra_job

if TYPE_CHECKING:
    from pathlib import Path

    from omegaconf import DictConfig

PROGRESS_FILE = "progress.jsonl"


def sweep_overrides(overrides: list[str], sweeper_params: dict | None = None) -> list:
    """The multirun's overrides, parsed: a sweep file's `hydra.sweeper.params` first, and the
    command line winning for a key given twice, as in Hydra's basic sweeper."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    lines = [f"{k}={v}" for k, v in (sweeper_params or {}).items()] + list(overrides)
    by_key = {o.key_or_group: o for o in OverridesParser.create().parse_overrides(lines)}
    return list(by_key.values())


def count_jobs(parsed: list) -> int | None:
    """Jobs in the multirun: the product of the sweep overrides' lengths (None if unknown)."""
    n = 1
    for o in parsed:
        if o.is_sweep_override():
            try:
                n *= len(list(o.sweep_string_iterator()))
            except Exception:  # a glob or an interval: only the sweeper can expand it
                return None
    return n


def parallel_jobs(launcher: DictConfig) -> int:
    """How many jobs the launcher runs at once (joblib's n_jobs; one otherwise)."""
    n = int(launcher.get("n_jobs") or 1)
    return max(1, n if n > 0 else (os.cpu_count() or 1) + 1 + n)  # joblib: -1 = every core


def duration(seconds: float) -> str:
    """`42 s`, `2 min 10 s`, `1 h 5 min`."""
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"


def time_left(jobs: list[dict], total: int | None, parallel: int,
              elapsed_s: float) -> float | None:
    """Seconds until the sweep ends: its jobs' mean time, over the waves of `parallel` jobs
    that the jobs not skipped so far make, less the time gone (None before a job has run)."""
    ran = [j["seconds"] for j in jobs if not j["skipped"]]
    if total is None or not ran:
        return None
    waves = math.ceil((total - (len(jobs) - len(ran))) / parallel)
    return max(sum(ran) / len(ran) * waves - elapsed_s, 0.0)


def progress_line(done: int, total: int | None, label: str, outcome: str, elapsed_s: float,
                  left_s: float | None) -> str:
    """The line a job prints when it ends: `done` of `total`, and the time left."""
    head = f"multires_q: sweep {done}/{total or '?'} done ({label}: {outcome})"
    if total is not None and done >= total:
        return f"{head}; the sweep took {duration(elapsed_s)}"
    if left_s is None:
        return f"{head}; time left not known yet"
    return f"{head}; " + ("nearly done" if left_s < 1 else f"about {duration(left_s)} left")


def outcome(summary: dict | None, skipped: bool) -> str:
    """What a job's summary says: its composite success, or why there is none."""
    if summary is None:
        return "failed"
    comp = (summary.get("composite_success") or {}).get("mean")
    text = "no composite success" if comp is None else f"composite success {comp:.3f}"
    return f"{text}, already complete" if skipped else text


def start(path: Path, total: int | None, parallel: int, swept: list[str]) -> None:
    """Begin a sweep's progress file (a restart replaces the one before)."""
    write_text(path, json.dumps({"start": time.time(), "jobs": total, "parallel": parallel,
                                 "swept": swept}) + "\n")


def job_label(overrides: list[str], swept: list[str]) -> str | None:
    """The job's values of the swept settings (`discretization.g_f=0.25,discretization.M=3`)."""
    mine = [o for o in overrides if o.split("=", 1)[0].lstrip("+~") in swept]
    return ",".join(mine) or None


def finish(path: Path, overrides: list[str], summary: dict | None, summary_mtime: float | None,
           seconds: float, fallback_label: str) -> str:
    """Append a finished job's line to the progress file; return the line to print."""
    header = json.loads(path.read_text().splitlines()[0])
    skipped = summary_mtime is not None and summary_mtime < header["start"]
    token = uuid.uuid4().hex
    label = job_label(overrides, header["swept"]) or fallback_label
    entry = {"job": label, "token": token, "skipped": skipped, "seconds": seconds,
             "outcome": outcome(summary, skipped)}
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    try:
        os.write(fd, (json.dumps(entry) + "\n").encode())
    finally:
        os.close(fd)
    jobs = [json.loads(line) for line in path.read_text().splitlines()[1:]]
    done = next(i for i, j in enumerate(jobs, start=1) if j["token"] == token)
    elapsed = time.time() - header["start"]
    return progress_line(done, header["jobs"], label, entry["outcome"], elapsed,
                         time_left(jobs[:done], header["jobs"], header["parallel"], elapsed))


try:  # the callback is only needed when Hydra is present (it always is for experiments)
    from hydra.experimental.callback import Callback

    class SweepProgressCallback(Callback):
        """Hydra callback: count a multirun's jobs at its start, report each at its end."""

        def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
            from omegaconf import OmegaConf

            params = config.hydra.sweeper.get("params")
            parsed = sweep_overrides([str(o) for o in config.hydra.overrides.task],
                                     OmegaConf.to_container(params) if params else None)
            swept = [o.key_or_group.lstrip("+~") for o in parsed if o.is_sweep_override()]
            start(hydra_job.sweep_dir(config) / PROGRESS_FILE, count_jobs(parsed),
                  parallel_jobs(config.hydra.launcher), swept)

        def on_job_start(self, config: DictConfig, **kwargs: Any) -> None:
            self.job_started = time.monotonic()

        def on_job_end(self, config: DictConfig, job_return: Any, **kwargs: Any) -> None:
            if not hydra_job.is_multirun(config):
                return
            path = hydra_job.sweep_dir(config) / PROGRESS_FILE
            if not path.is_file():  # a job started by hand, outside the multirun
                return
            run_dir = hydra_job.run_dir(config)
            summary = hydra_job.read_summary(run_dir)
            mtime = (run_dir / "summary.json").stat().st_mtime if summary else None
            seconds = time.monotonic() - getattr(self, "job_started", time.monotonic())
            print(finish(path, [str(o) for o in config.hydra.overrides.task], summary, mtime,
                         seconds, hydra_job.label(config)), flush=True)

except ImportError:  # pragma: no cover
    pass
