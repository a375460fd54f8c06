"""Sweeps as a researcher runs them: `experiments/run.py -m ...` in a subprocess, at the smoke size.

Covers the sweeps: one directory and one complete summary.json per job, a line per finished job
with the count and the time left, the aggregated table and figure (by the Hydra callback and by
`experiments/aggregate.py`), the `+sweep=gf_M` file, a restarted sweep that skips finished
jobs, and results that do not depend on the launcher (basic, joblib, submitit's local executor,
all real).

Every command runs with a temporary working directory, so the default panel cache
(`panel.cache_dir=.cache/panel`, relative) lands there, is shared by all jobs of this module, and
never touches the checkout; overriding `panel.cache_dir` instead would put the path into every
job's directory name (`hydra.sweep.subdir` is the override dirname).
"""

from __future__ import annotations

import csv
import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import GF_SWEEP, TIMEOUT_S, TINY, mlflow_runs, run_env, run_py, tensorboard_scalars

from multires_q.reporting import aggregate, sweep_progress

ROOT = Path(__file__).resolve().parents[1]
AGGREGATE = ROOT / "experiments" / "aggregate.py"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def summaries(sweep_dir: Path) -> dict[float, tuple[Path, dict]]:
    """Every job's summary.json below `sweep_dir`, keyed by the job's g_f."""
    out = {}
    for path in aggregate.summary_paths(sweep_dir):
        data = json.loads(path.read_text())
        out[data["config"]["discretization"]["g_f"]] = (path, data)
    return out


def result_numbers(summary: dict) -> dict:
    """The numbers a job reports (no timings, paths or provenance)."""
    single = summary["single_resolution"]
    return {
        "levels": [{k: lvl[k] for k in ("spacing", "lower", "upper", "goal_band", "states",
                                        "state_action_pairs", "pseudo_goals", "success_curve",
                                        "episodes_to_98", "env_steps")}
                   for lvl in summary["levels"]],
        "composite_success": summary["composite_success"],
        "multiresolution": summary["multiresolution"],
        "single_resolution": {k: single.get(k) for k in ("states", "state_action_pairs",
                                                         "success_curve", "env_steps")},
        "seeds": summary["seeds"],
        "config_fingerprint": summary["config_fingerprint"],
    }


def assert_same_q_tables(job_a: Path, job_b: Path) -> None:
    """Both jobs saved bit-identical Q tables, snapshots and success arrays."""
    with np.load(job_a / "q_tables.npz") as a, np.load(job_b / "q_tables.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for name in a.files:
            if name != "config_json":
                np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@pytest.mark.slow
def test_multirun_gives_each_job_its_own_directory_and_complete_summary(sweep):
    jobs = summaries(sweep.dir)
    assert sorted(jobs) == [0.25, 0.5]
    dirs = {path.parent for path, _ in jobs.values()}
    assert len(dirs) == 2 and all(d.parent == sweep.dir for d in dirs)
    for g_f, (path, data) in jobs.items():
        assert data["complete"] is True
        assert "discretization.g_f=" + str(g_f) in path.parent.name
        h2 = {0.5: [0.5, 0.25], 0.25: [0.25, 0.125]}[g_f]
        assert [lvl["spacing"] for lvl in data["levels"]] == [[1.0, 0.5], h2]
        # Level 2 is [10, 18] x [1, 2]: 17 x 5 = 85 vertices at g_f = 0.5, 33 x 9 = 297 at
        # 0.25; Eq. 8 removes the 27 level-1 vertices inside it (99 + n2 - 27).
        assert data["levels"][1]["states"] == {0.5: 85, 0.25: 297}[g_f]
        assert data["multiresolution"]["states"] == {0.5: 157, 0.25: 369}[g_f]
        # Eq. 10: (8/h1 + 1)(5/h2 + 1) = 17 x 21 and 33 x 41.
        assert data["single_resolution"]["states"] == {0.5: 357, 0.25: 1353}[g_f]
        for lvl in data["levels"]:
            assert [row[0] for row in lvl["success_curve"]] == [100, 200]
        c = data["composite_success"]
        assert 0 <= c["lower"] <= c["mean"] <= c["upper"] <= 1
        for name in ("fig6_success.png", "fig7_value_policy.png", "q_tables.npz", "table4.md"):
            assert (path.parent / name).is_file(), name
    # A finer second level holds more states.
    assert jobs[0.25][1]["levels"][1]["states"] > jobs[0.5][1]["levels"][1]["states"]


@pytest.mark.slow
def test_multirun_end_aggregates_one_table_and_one_figure(sweep):
    for name in ("results.csv", "results.md", "results.png"):
        assert (sweep.dir / name).is_file(), name
    assert (sweep.dir / "results.png").read_bytes()[:8] == PNG_MAGIC
    with open(sweep.dir / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    jobs = summaries(sweep.dir)
    for row in rows:
        path, data = jobs[float(row["g_f"])]
        assert row["job"] == path.parent.name
        assert int(row["M"]) == 2 and int(row["num_seeds"]) == 1
        assert float(row["composite_success"]) == data["composite_success"]["mean"]
        assert float(row["composite_ceiling"]) == data["optimal_policy"]["composite"]["mean"]
        assert int(row["states"]) == data["multiresolution"]["states"]
        assert int(row["single_states"]) == data["single_resolution"]["states"]
        assert row["episodes_to_98"] == " / ".join(
            "-" if lvl["episodes_to_98"] is None else str(lvl["episodes_to_98"])
            for lvl in data["levels"])
    md = (sweep.dir / "results.md").read_text().splitlines()
    assert len(md) == 2 + 2 and md[0].startswith("| job | g_f | M |")


@pytest.mark.slow
def test_aggregate_script_reproduces_the_callbacks_results(sweep):
    before = {name: (sweep.dir / name).read_bytes() for name in ("results.csv", "results.md")}
    for name in ("results.csv", "results.md", "results.png"):
        (sweep.dir / name).unlink()
    proc = run_py(str(sweep.dir), cwd=sweep.dir.parent, script=AGGREGATE)
    for name, content in before.items():
        assert (sweep.dir / name).read_bytes() == content, name
    assert (sweep.dir / "results.png").read_bytes()[:8] == PNG_MAGIC
    assert proc.stdout == before["results.md"].decode()


def test_aggregate_script_rejects_a_missing_directory(tmp_path):
    missing = tmp_path / "no_such_sweep"
    proc = subprocess.run([sys.executable, str(AGGREGATE), str(missing)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=TIMEOUT_S, env=run_env())
    assert proc.returncode == 2
    assert "is not a directory" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_restarted_sweep_skips_finished_jobs_and_leaves_their_summary_unchanged(sweep):
    skipped = [line for line in sweep.restart.stdout.splitlines() if "skipping" in line]
    assert skipped, sweep.restart.stdout
    # Only the finished job says so (in its log line and its printed line); the killed one reruns.
    assert all(str(sweep.first_summary) in line for line in skipped), skipped
    assert sweep.first_summary.read_bytes() == sweep.first_bytes
    assert sweep.first_summary.stat().st_mtime_ns == sweep.first_mtime_ns
    jobs = summaries(sweep.dir)
    assert len(jobs) == 2 and all(data["complete"] for _, data in jobs.values())


def test_gf_M_sweep_file_is_a_multirun_of_the_12_jobs_of_the_paper_grid(tmp_path):
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    proc = run_py("+sweep=gf_M", "--cfg", "hydra", cwd=tmp_path)
    hydra_cfg = OmegaConf.create(proc.stdout).hydra
    assert hydra_cfg.mode == "MULTIRUN"  # no -m needed
    params = OmegaConf.to_container(hydra_cfg.sweeper.params)
    # Expand exactly as Hydra's basic sweeper does when it launches the jobs.
    overrides = OverridesParser.create().parse_overrides([f"{k}={v}" for k, v in params.items()])
    (batch,) = BasicSweeper.split_arguments(overrides, None)
    jobs = {tuple(sorted(job)) for job in batch}
    expected = {tuple(sorted((f"discretization.g_f={g}", f"discretization.M={m}")))
                for g, m in itertools.product(("0.1", "0.2", "0.25", "0.5"), ("2", "3", "4"))}
    assert len(batch) == 12 and jobs == expected


@pytest.mark.slow
def test_joblib_launcher_runs_jobs_in_parallel_with_the_basic_launchers_numbers(sweep,
                                                                                 sweep_workdir):
    sweep_dir = sweep_workdir / "joblib"
    # Tracked, to see two processes log into one fresh MLflow store without a race.
    proc = run_py("-m", GF_SWEEP, *TINY, "launcher=joblib", "tracker=mlflow",
                  f"hydra.sweep.dir={sweep_dir}", cwd=sweep_workdir)
    assert "Joblib.Parallel(n_jobs=2" in proc.stdout + proc.stderr
    (runs,) = mlflow_runs(sweep_dir).values()
    assert sorted(r.data.params["discretization.g_f"] for r in runs) == ["0.25", "0.5"]
    assert all(r.data.tags["multires_q.logged"] == "true" for r in runs)
    # Each worker reports its job, and the two never claim the same count.
    for k in (1, 2):
        assert proc.stdout.count(f"multires_q: sweep {k}/2 done (discretization.g_f=") == 1
    basic, joblib = summaries(sweep.dir), summaries(sweep_dir)
    assert sorted(joblib) == [0.25, 0.5]
    for g_f in joblib:
        assert joblib[g_f][1]["complete"] is True
        assert result_numbers(joblib[g_f][1]) == result_numbers(basic[g_f][1])
        assert_same_q_tables(joblib[g_f][0].parent, basic[g_f][0].parent)
    assert (sweep_dir / "results.csv").is_file()


@pytest.mark.slow
def test_submitit_local_runs_a_job_of_the_sweep_file_with_the_basic_launchers_numbers(sweep,
                                                                                      sweep_workdir):
    sweep_dir = sweep_workdir / "submitit"
    # The sweep file, narrowed on the command line to the basic sweep's g_f = 0.5 job.
    run_py("+sweep=gf_M", "discretization.g_f=0.5", "discretization.M=2", *TINY,
           "launcher=submitit_local", "tracker=tensorboard", f"hydra.sweep.dir={sweep_dir}",
           cwd=sweep_workdir)
    logs = list((sweep_dir / ".submitit").rglob("*_log.out"))
    assert logs, "the job did not go through submitit's executor"
    jobs = summaries(sweep_dir)
    assert sorted(jobs) == [0.5]
    path, data = jobs[0.5]
    assert data["complete"] is True
    assert result_numbers(data) == result_numbers(summaries(sweep.dir)[0.5][1])
    assert_same_q_tables(path.parent, summaries(sweep.dir)[0.5][0].parent)
    assert (sweep_dir / "results.csv").is_file()
    # tracker=tensorboard: the job's curves as event files in its directory.
    assert tensorboard_scalars(path.parent / "tensorboard")["level_2/success"] == [
        (row[0], pytest.approx(row[1])) for row in data["levels"][1]["success_curve"]]


@pytest.mark.slow
def test_a_sweep_prints_a_line_per_finished_job_with_the_count_and_the_time_left(sweep):
    (first,) = [line for line in sweep.interrupted_log.splitlines() if "sweep 1/2" in line]
    assert first.startswith("multires_q: sweep 1/2 done (discretization.g_f=0.5: composite "
                            "success ")
    assert first.endswith(" left") and "; about " in first  # measured on the first job
    restart = [line for line in sweep.restart.stdout.splitlines() if "multires_q: sweep" in line]
    assert len(restart) == 2
    assert restart[0].startswith("multires_q: sweep 1/2 done (discretization.g_f=0.5: ")
    assert "already complete); time left not known yet" in restart[0]  # skipped: no timing
    assert restart[1].startswith("multires_q: sweep 2/2 done (discretization.g_f=0.25: ")
    assert "; the sweep took " in restart[1]


def test_the_job_count_is_what_hydras_basic_sweeper_launches():
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    grid = {"discretization.g_f": "0.1,0.2,0.25,0.5", "discretization.M": "2,3,4"}
    for command_line, expected in (([], 12), (["discretization.M=3"], 4),
                                   (["seed=range(0,3)", "num_seeds=2"], 36)):
        parsed = sweep_progress.sweep_overrides(command_line, grid)
        (batch,) = BasicSweeper.split_arguments(parsed, None)
        assert sweep_progress.count_jobs(parsed) == len(batch) == expected


@pytest.mark.parametrize(("done", "total", "left", "expected"), [
    (3, 8, 130.4, "multires_q: sweep 3/8 done (g_f=0.25: ok); about 2 min 10 s left"),
    (1, 8, None, "multires_q: sweep 1/8 done (g_f=0.25: ok); time left not known yet"),
    (7, 8, 0.4, "multires_q: sweep 7/8 done (g_f=0.25: ok); nearly done"),
    (8, 8, 0.0, "multires_q: sweep 8/8 done (g_f=0.25: ok); the sweep took 1 h 2 min"),
])
def test_the_progress_line_says_the_count_and_the_time_left(done, total, left, expected):
    assert sweep_progress.progress_line(done, total, "g_f=0.25", "ok", 3725.0, left) == expected


def test_the_time_left_counts_waves_of_parallel_jobs_and_ignores_skipped_ones():
    ran = {"skipped": False, "seconds": 60.0}
    skipped = {"skipped": True, "seconds": 0.5}
    # 8 jobs one at a time, 2 run in 120 s: 6 more minutes.
    assert sweep_progress.time_left([ran, ran], 8, 1, 120.0) == 360.0
    # Two at a time, the first of a pair just ended: its twin ends now too, then 3 more waves.
    assert sweep_progress.time_left([ran], 8, 2, 60.0) == 180.0
    # A skipped job takes no time and tells nothing: 3 jobs left to run after one of 60 s.
    assert sweep_progress.time_left([skipped, ran], 5, 1, 61.0) == pytest.approx(179.0)
    assert sweep_progress.time_left([skipped], 5, 1, 1.0) is None
