"""Aggregate a sweep: one table (CSV + Markdown) and one figure from every job's summary.json.

Runs automatically at the end of a multirun (Hydra callback `AggregateCallback`, configured in
`configs/config.yaml`) and by hand on any directory: `python experiments/aggregate.py <dir>`.
"""

from __future__ import annotations

import csv
import io
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from multires_q.core.io import save_figure, write_text
from multires_q.reporting.tracker import ARTIFACT_FOLDER

if TYPE_CHECKING:
    import os

    from omegaconf import DictConfig

log = logging.getLogger("multires_q")

# Table IV and Section VI of the paper (g_f = 0.2, M = 3).
PAPER_POINT = {"g_f": 0.2, "M": 3, "states": 8881, "state_action_pairs": 35524,
               "single_states": 100651, "composite_success": 0.99}

COLUMNS = ("job", "g_f", "M", "rule", "num_seeds", "composite_success", "composite_lower",
           "composite_upper", "composite_ceiling", "episodes_to_98", "states", "state_action_pairs",
           "single_states", "single_state_action_pairs", "single_final_success", "total_s",
           "skipped")


def summary_paths(sweep_dir: str | os.PathLike) -> list[Path]:
    """Every job's summary.json below `sweep_dir`, sorted (not the tracker's artifact copies)."""
    root = Path(sweep_dir)
    return [p for p in sorted(root.rglob("summary.json"))
            if ARTIFACT_FOLDER not in p.relative_to(root).parts]


def load_summaries(sweep_dir: str | os.PathLike) -> list[tuple[Path, dict]]:
    """Every complete summary.json below `sweep_dir`, sorted by path."""
    out = []
    for path in summary_paths(sweep_dir):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            log.warning("skipping unreadable %s: %s", path, err)
            continue
        if data.get("complete"):
            out.append((path, data))
        else:
            log.warning("skipping incomplete %s", path)
    return out


def summary_row(path: Path, data: dict, root: Path) -> dict:
    """One table row from one job summary."""
    disc = data["config"]["discretization"]
    comp = data.get("composite_success") or {}
    single = data.get("single_resolution") or {}
    curve = single.get("success_curve") or []
    multi = data.get("multiresolution") or {}
    ceiling = ((data.get("optimal_policy") or {}).get("composite") or {}).get("mean")
    return {
        "job": str(path.parent.relative_to(root)) or ".",
        "g_f": disc["g_f"],
        "M": disc["M"],
        "rule": disc["rule"],
        "num_seeds": len(data.get("seeds", [])),
        "composite_success": comp.get("mean"),
        "composite_lower": comp.get("lower"),
        "composite_upper": comp.get("upper"),
        "composite_ceiling": ceiling,  # the same test on Q* (None: a level too big for it)
        "episodes_to_98": " / ".join(
            "-" if lvl.get("episodes_to_98") is None else str(lvl["episodes_to_98"])
            for lvl in data.get("levels", [])
        ),
        "states": multi.get("states"),
        "state_action_pairs": multi.get("state_action_pairs"),
        "single_states": single.get("states"),
        "single_state_action_pairs": single.get("state_action_pairs"),
        "single_final_success": curve[-1][1] if curve else None,
        "total_s": (data.get("timings_s") or {}).get("total"),
        "skipped": skipped_text(data),
    }


def skipped_text(data: dict) -> str | None:
    """What a job did not run, from summary.json's `skipped` entries (baseline, ceiling)."""
    parts = []
    for name, entry in (("baseline", (data.get("single_resolution") or {}).get("skipped")),
                        ("ceiling", (data.get("optimal_policy") or {}).get("skipped"))):
        if entry:
            size = "" if entry.get("states") is None else f" {entry['states']:,} states"
            limit = "" if entry.get("limit") is None else f" > {entry['limit']:,}"
            parts.append(f"{name}:{size}{limit} ({entry['reason']})")
    return "; ".join(parts) or None


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def to_markdown(rows: list[dict]) -> str:
    """Rows as a GitHub Markdown table."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def to_csv(rows: list[dict]) -> str:
    """Rows as CSV text."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def plot_sweep(rows: list[dict], path: str | os.PathLike, *, dpi: int = 110) -> None:
    """Composite success, states, state-action pairs and finest-level episodes-to-98 % vs g_f."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7))
    by_m: dict[int, list[dict]] = {}
    for r in rows:
        by_m.setdefault(r["M"], []).append(r)
    for m, group in sorted(by_m.items()):
        group = sorted(group, key=lambda r: r["g_f"])
        g = [r["g_f"] for r in group]

        def col(key: str, group: list[dict] = group) -> list[float]:
            return [np.nan if r[key] is None else r[key] for r in group]

        axes[0, 0].plot(g, col("composite_success"), "-o", label=f"M = {m}")
        axes[0, 1].plot(g, col("states"), "-o", label=f"M = {m}")
        axes[0, 1].plot(g, col("single_states"), "--", color="0.6")
        axes[1, 0].plot(g, col("state_action_pairs"), "-o", label=f"M = {m}")
        finest = [np.nan if r["episodes_to_98"].split(" / ")[-1] == "-"
                  else float(r["episodes_to_98"].split(" / ")[-1]) for r in group]
        axes[1, 1].plot(g, finest, "-o", label=f"M = {m}")
    p = PAPER_POINT
    axes[0, 0].plot(p["g_f"], p["composite_success"], "k*", ms=12, label="paper")
    axes[0, 1].plot(p["g_f"], p["states"], "k*", ms=12, label="paper")
    axes[1, 0].plot(p["g_f"], p["state_action_pairs"], "k*", ms=12, label="paper")
    titles = ("final composite success", "states (dashed: single resolution)",
              "state-action pairs", "finest level: episodes to 98 %")
    for ax, title in zip(axes.flat, titles, strict=True):
        ax.set_xlabel("g_f")
        ax.set_title(title)
        ax.legend(fontsize=8)
    for ax in (axes[0, 1], axes[1, 0]):
        ax.set_yscale("log")
    fig.tight_layout()
    save_figure(fig, path, dpi=dpi)
    plt.close(fig)


def aggregate(sweep_dir: str | os.PathLike) -> list[dict]:
    """Write `results.csv`, `results.md` and `results.png` into `sweep_dir`; return the rows."""
    root = Path(sweep_dir)
    rows = [summary_row(p, d, root) for p, d in load_summaries(root)]
    rows.sort(key=lambda r: (r["M"], r["g_f"], r["job"]))
    write_text(root / "results.csv", to_csv(rows))
    write_text(root / "results.md", to_markdown(rows))
    if rows:
        plot_sweep(rows, root / "results.png")
    log.info("aggregated %d jobs into %s/results.{csv,md,png}", len(rows), root)
    return rows


try:  # the callback is only needed when Hydra is present (it always is for experiments)
    from hydra.experimental.callback import Callback

    class AggregateCallback(Callback):
        """Hydra callback: aggregate the sweep directory when a multirun ends."""

        def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
            aggregate(config.hydra.sweep.dir)

except ImportError:  # pragma: no cover
    pass
