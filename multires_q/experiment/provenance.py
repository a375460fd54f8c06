"""What made a run: the result-determining config, its fingerprint, run-directory checks.

A run directory belongs to one config. `prepare_run_dir` refuses a directory made by another
config (resume and skip decisions rest on the fingerprint) and removes the temporaries a
killed run left; `provenance()` records the code, packages, host and devices beside the
numbers.
"""

from __future__ import annotations

import hashlib
import json
import logging
import platform
import subprocess
import sys
from pathlib import Path

from multires_q.core.errors import ConfigError, one_line
from multires_q.core.io import remove_temporaries
from multires_q.settings import schema

log = logging.getLogger("multires_q")

# Keys of the config that never change a result (excluded from the fingerprint).
NON_RESULT_KEYS = ("progress", "figures", "resume", "compile_cache_dir", "panel.cache_dir",
                   "panel.use_cache", "baseline.concurrent", "limits", "tracker", "dqn.tuning",
                   "ppo.tuning")
PACKAGES = ("jax", "jaxlib", "numpy", "scipy", "optax", "chex", "hydra-core", "matplotlib")


def result_config(cfg: schema.Config) -> dict:
    """The part of the config that determines the results."""
    d = schema.to_dict(cfg)
    for key in NON_RESULT_KEYS:
        *parents, leaf = key.split(".")
        node = d
        for parent in parents:
            node = node[parent]
        node.pop(leaf, None)
    for agent in ("dqn", "ppo"):  # only the learner that is trained reads its settings
        if cfg.learner != agent:
            d.pop(agent, None)
    if cfg.plant == schema.PlantConfig():  # the panel plant: fingerprints as before plants
        d.pop("plant", None)
    if not cfg.discretization.area_final:
        d["discretization"].pop("area_final", None)
    if cfg.goal.output == "c_l":
        d["goal"].pop("output", None)
    if not cfg.evaluation.optimum and cfg.evaluation.optimum_h is None:
        d["evaluation"].pop("optimum", None)
        d["evaluation"].pop("optimum_h", None)
    return d


def config_fingerprint(cfg: schema.Config) -> str:
    """sha256 of the result-determining config (used for resume and skip decisions)."""
    text = json.dumps(result_config(cfg), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def config_diff(a: dict, b: dict, prefix: str = "") -> list[str]:
    """`key: a (in directory) vs b (requested)` for every leaf where two config dicts differ."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, "<missing>"), b.get(k, "<missing>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {va!r} (in directory) vs {vb!r} (requested)")
    return out


def check_run_dir(cfg: schema.Config, run_dir: Path) -> None:
    """Refuse to continue a run directory that was made by a different config."""
    path = Path(run_dir) / "run_config.json"
    if not path.is_file():
        return
    try:
        previous = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        log.warning("%s is unreadable (%s); treating %s as a fresh run", path, one_line(err),
                    run_dir)
        return
    if previous.get("fingerprint") != config_fingerprint(cfg):
        diffs = config_diff(previous.get("config", {}), result_config(cfg))
        shown = "; ".join(diffs[:4]) + (" ..." if len(diffs) > 4 else "")
        raise ConfigError(
            f"resume directory {str(run_dir)!r} was made with a different config: {shown}"
        )


def prepare_run_dir(cfg: schema.Config, run_dir: Path) -> Path:
    """Create `run_dir`, refuse a foreign one, and delete a killed run's temporary files."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    check_run_dir(cfg, run_dir)
    for d in (run_dir, run_dir / "checkpoints"):  # left by a killed run; this run owns the dir
        for stale in remove_temporaries(d):
            log.info("removed %s, a temporary file of an interrupted run", stale)
    return run_dir


def provenance() -> dict:
    """Git commit, package versions, host and JAX backend: what a reader needs to trust a run."""
    import jax

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=5).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                    cwd=root, capture_output=True, text=True,
                                    timeout=5).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = None, None
    from importlib.metadata import PackageNotFoundError, version

    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = version(pkg)
        except PackageNotFoundError:
            versions[pkg] = None
    return {"git_commit": commit, "git_dirty": dirty, "python": sys.version.split()[0],
            "versions": versions, "host": platform.node(), "platform": platform.platform(),
            "jax_backend": jax.default_backend(), "devices": [str(d) for d in jax.devices()]}
