"""What a Hydra callback knows of a job from its config: directories, label, summary.

The callbacks of `configs/config.yaml` run beside the job, not inside it, so they find
its results where the job put them: the `resume=` directory when one is given, else Hydra's
output directory (the choice `experiment.cli.run_from_dictconfig` makes).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from omegaconf import DictConfig


def launch_dir(config: DictConfig) -> Path:
    """The directory the command was started in (relative settings resolve against it)."""
    return Path(config.hydra.runtime.cwd)


def is_multirun(config: DictConfig) -> bool:
    """True for a job of a multirun (`-m`, or a sweep file)."""
    from hydra.types import RunMode

    return config.hydra.mode == RunMode.MULTIRUN


def sweep_dir(config: DictConfig) -> Path:
    """The multirun's directory, absolute."""
    return (launch_dir(config) / str(config.hydra.sweep.dir)).resolve()


def run_dir(config: DictConfig) -> Path:
    """The job's run directory, absolute: `resume=` wins over Hydra's output directory."""
    resume = config.get("resume")
    return (launch_dir(config) / str(resume or config.hydra.runtime.output_dir)).resolve()


def label(config: DictConfig) -> str:
    """The job's overrides as its directory name says them (`discretization.g_f=0.25`)."""
    job = config.hydra.job
    return str(job.get("override_dirname") or "") or f"job {job.get('num', 0)}"


def read_summary(directory: Path) -> dict | None:
    """The run's complete summary.json, or None (missing, unreadable or incomplete)."""
    try:
        data = json.loads((directory / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if data.get("complete") else None
