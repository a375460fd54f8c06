"""Nothing lost on interruption, bit-for-bit reproducibility, and one-line errors from the CLI."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = [sys.executable, str(ROOT / "experiments" / "run.py")]
# Small but long enough that level 2 and the baseline are still running when level 1 is done.
SIZE = ["experiment=smoke", "progress=false", "num_seeds=2", "evaluation.runs=100",
        "agent.episodes_per_level=1000", "agent.record_every=100", "num_envs=1",
        "baseline.episodes=1000"]
RESULT_KEYS = ("levels", "composite_success", "multiresolution", "single_resolution", "seeds",
               "config", "goal", "config_fingerprint")


def _cmd(run_dir, panel_cache, *extra):
    return [*RUN, *SIZE, f"hydra.run.dir={run_dir}", f"panel.cache_dir={panel_cache}", *extra]


def _run(run_dir, panel_cache, *extra):
    proc = subprocess.run(_cmd(run_dir, panel_cache, *extra), cwd=ROOT, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((run_dir / "summary.json").read_text())


def _results(summary: dict) -> dict:
    return {k: summary[k] for k in RESULT_KEYS}


def _arrays(run_dir: Path) -> dict:
    with np.load(run_dir / "q_tables.npz") as d:
        return {k: d[k] for k in d.files}


@pytest.fixture(scope="module")
def reference(tmp_path_factory, panel_cache):
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    return run_dir, _run(run_dir, panel_cache)


def test_same_config_and_seed_give_bit_identical_numbers_and_q_tables(reference, panel_cache,
                                                                      tmp_path):
    ref_dir, ref = reference
    again = _run(tmp_path / "again", panel_cache)
    assert _results(again) == _results(ref)
    a, b = _arrays(ref_dir), _arrays(tmp_path / "again")
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_baseline_beside_or_after_the_levels_gives_the_same_numbers(reference, panel_cache,
                                                                      tmp_path):
    """`baseline.concurrent` only changes the schedule: numbers, tables and fingerprint agree."""
    ref_dir, ref = reference
    assert ref["config"]["baseline"]["concurrent"] is True and ref["single_resolution"]["trained"]
    seq = _run(tmp_path / "sequential", panel_cache, "baseline.concurrent=false")
    assert _results(seq) == {**_results(ref), "config": seq["config"]}
    assert {**seq["config"], "baseline": ref["config"]["baseline"]} == ref["config"]
    a, b = _arrays(ref_dir), _arrays(tmp_path / "sequential")
    for key in a.keys() - {"config_json"}:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_another_seed_gives_other_numbers(reference):
    # The run's seeds come from `seed` (adapter.seeds, test_adapter) and each seed's numbers
    # are its own: the two seeds of the reference run differ (a third run with seed=7 only
    # repeated that, at the cost of a whole run).
    ref_dir, ref = reference
    assert ref["seeds"] == [0, 1]
    q = _arrays(ref_dir)["level1_q"]
    assert q.shape[0] == 2 and not np.array_equal(q[0], q[1])


@pytest.mark.slow
def test_a_run_killed_after_level_1_resumes_bit_identically(reference, panel_cache, tmp_path):
    ref_dir, ref = reference
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(run_dir, panel_cache), cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    level1 = run_dir / "checkpoints" / "level_1.npz"
    deadline = time.monotonic() + 600
    while not level1.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert level1.exists(), "level 1 never finished"
    assert not (run_dir / "summary.json").exists(), "the run finished before it could be killed"
    level1_bytes = level1.read_bytes()
    # No half-written file under a final name: every checkpoint that exists is complete. (A
    # writer killed mid-write, e.g. the baseline thread, can only leave a dot-temporary.)
    for path in (run_dir / "checkpoints").glob("[!.]*.npz"):
        with np.load(path) as d:
            assert d.files, path

    resumed = _run(run_dir, panel_cache)  # the same command in the same directory
    assert not [p for p in run_dir.rglob(".*") if p.is_file() and ".hydra" not in p.parts]
    log = (run_dir / "run.log").read_text()
    assert "level 1: loaded from checkpoint" in log
    assert level1.read_bytes() == level1_bytes  # level 1 was not recomputed
    assert _results(resumed) == _results(ref)
    a, b = _arrays(ref_dir), _arrays(run_dir)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


# Runs experiments/run.py with `module:attr` wrapped to send this process `signal` on its first
# call: the signal then arrives at a known moment (inside a table, a learner call, the Monte
# Carlo test, a figure), as a terminal's Ctrl-C or a scheduler's SIGTERM would.
SIGNAL_DRIVER = """
import importlib, os, runpy, signal, sys
target, signame, script, *args = sys.argv[1:]
module, _, attr = target.partition(":")
owner = importlib.import_module(module)
*path, name = attr.split(".")
for part in path:
    owner = getattr(owner, part)
real, sent = getattr(owner, name), []
def patched(*a, **k):
    if not sent:
        sent.append(os.kill(os.getpid(), getattr(signal, signame)))
    return real(*a, **k)
setattr(owner, name, patched)
sys.argv = [script, *args]
runpy.run_path(script, run_name="__main__")
"""


def _stop_line(proc: subprocess.CompletedProcess, code: int) -> str:
    """The stopped run's one line, after checking its exit status and that nothing else shows."""
    assert proc.returncode == code, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr and "terminate called" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q:")]
    assert len(lines) == 1, proc.stderr[-3000:]
    return lines[0]


def _stopped_at(cmd: list[str], target: str, signame: str) -> str:
    proc = subprocess.run([sys.executable, "-c", SIGNAL_DRIVER, target, signame, *cmd[1:]],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    return _stop_line(proc, 128 + getattr(signal, signame))


def _ctrl_c_once_level_1_is_done(cmd: list[str], run_dir: Path) -> str:
    """SIGINT to the run's process group (the run, its baseline thread, any panel workers at
    once), as soon as level 1's checkpoint appears; the stop line."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    level1 = run_dir / "checkpoints" / "level_1.npz"
    deadline = time.monotonic() + 600
    while not level1.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=600)
    line = _stop_line(subprocess.CompletedProcess(proc.args, proc.returncode, out, err), 130)
    assert line.startswith("multires_q: SIGINT: stopped during "), line
    return line


@pytest.mark.slow
def test_a_run_stopped_by_a_signal_anywhere_resumes_to_the_uninterrupted_numbers(reference,
                                                                                tmp_path):
    """SIGTERM / SIGINT during a table, learning, the Monte Carlo test and the figures.

    One directory, stopped five times, each time at a later moment (a cold table cache, so the
    first stop lands inside a table; the second and third stop learning, the third by a Ctrl-C
    to the process group): each stop exits 128 + signal with one line saying where it stopped,
    what it kept and how to resume; the command it prints then finishes the run with the
    uninterrupted run's numbers and tables, bit for bit.
    """
    ref_dir, ref = reference
    run_dir = tmp_path / "stopped"
    cmd = _cmd(run_dir, tmp_path / "cold_cache")
    moments = [("multires_q.aero.fit:fitted_coefficients", "SIGTERM", "the c_l tables"),
               ("multires_q.learning.qlearning:train_chunks", "SIGINT", "learning level 1"),
               ("multires_q.learning.composite:composite_success", "SIGTERM",
                "the Monte Carlo test of the composite agent"),
               ("matplotlib.figure:Figure.savefig", "SIGINT", "the figures and tables")]
    lines = []
    for target, signame, phase in moments:
        line = _stopped_at(cmd, target, signame)
        assert line.startswith(f"multires_q: {signame}: stopped during {phase}; "), line
        assert not (run_dir / "summary.json").exists()
        lines.append(line)
        if phase == "learning level 1":  # and a terminal's Ctrl-C, to the whole process group
            lines.append(_ctrl_c_once_level_1_is_done(cmd, run_dir))
    assert "nothing finished yet" in lines[0] and "nothing finished yet" in lines[1]
    assert "kept the checkpoints of level_1" in lines[2]
    assert "kept the checkpoints of level_1, level_2" in lines[3]
    assert all(f"hydra.run.dir={run_dir}" in ln for ln in lines)
    resume = shlex.split(lines[-1].split("; resume: ", 1)[1])
    assert resume[:2] == ["python", RUN[1]]
    proc = subprocess.run([sys.executable, *resume[1:]], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    log = (run_dir / "run.log").read_text()
    assert "level 1: loaded from checkpoint" in log and "level 2: loaded from checkpoint" in log
    resumed = json.loads((run_dir / "summary.json").read_text())
    # The same numbers and fingerprint; the config differs only in its (cold) cache folder.
    assert _results(resumed) == {**_results(ref), "config": resumed["config"]}
    assert resumed["config"]["panel"] == {**ref["config"]["panel"],
                                          "cache_dir": str(tmp_path / "cold_cache")}
    a, b = _arrays(ref_dir), _arrays(run_dir)
    assert a.keys() == b.keys()
    for key in a.keys() - {"config_json"}:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def _submitit_tasks(sweep_dir: Path) -> list[int]:
    """Process ids of the submitit job tasks working for `sweep_dir` (from /proc)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0") if entry.name.isdigit() else []
        except OSError:
            continue
        if b"submitit.core._submit" in argv and any(str(sweep_dir).encode() in a for a in argv):
            pids.append(int(entry.name))
    return pids


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/cmdline").exists(), reason="needs /proc")
def test_a_preempted_submitit_job_is_requeued_and_resumes_from_its_checkpoints(reference,
                                                                              panel_cache,
                                                                              tmp_path):
    """submitit's pre-emption signal (what `job._interrupt()` sends) while level 2 trains."""
    import submitit

    ref_dir, ref = reference
    sweep = tmp_path / "sweep"
    proc = subprocess.Popen([*RUN, "-m", "launcher=submitit_local", *SIZE,
                             f"hydra.sweep.dir={sweep}", f"panel.cache_dir={panel_cache}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 600
    while not list(sweep.rglob("level_1.npz")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    tasks = _submitit_tasks(sweep)
    assert len(tasks) == 1, tasks
    os.kill(tasks[0], submitit.JobEnvironment._usr_sig())  # noqa: SLF001
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    (summary_path,) = sweep.rglob("summary.json")
    job_dir = summary_path.parent
    job_err = "".join(p.read_text() for p in sweep.rglob(".submitit/*/*_log.err"))
    stops = [ln for ln in job_err.splitlines() if ln.startswith("multires_q:")]
    assert len(stops) == 1 and "submitit requeues this job" in stops[0], job_err[-3000:]
    assert "kept the checkpoints of level_1" in stops[0]
    job_out = "".join(p.read_text() for p in sweep.rglob(".submitit/*/*_log.out"))
    assert "Requeued job" in job_out and job_out.count("Starting with JobEnvironment") == 2
    assert "Traceback" not in job_err + job_out
    log = (job_dir / "run.log").read_text()
    assert "level 1: loaded from checkpoint" in log
    assert _results(json.loads(summary_path.read_text())) == _results(ref)
    a, b = _arrays(ref_dir), _arrays(job_dir)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_resume_option_continues_a_directory_and_refuses_a_different_config(reference,
                                                                            panel_cache):
    ref_dir, ref = reference
    proc = subprocess.run([*RUN, *SIZE, f"resume={ref_dir}", f"panel.cache_dir={panel_cache}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "skipping" in proc.stdout
    before = (ref_dir / "summary.json").read_bytes()
    proc = subprocess.run([*RUN, *SIZE, "seed=3", f"resume={ref_dir}",
                           f"panel.cache_dir={panel_cache}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1 and "different config" in lines[0] and "seed" in lines[0]
    assert (ref_dir / "summary.json").read_bytes() == before


FN = "plant=function plant.target=multires_q.testing.plants"
BAD_INPUT = [
    ("discretization.g_f=0", "discretization.g_f"),
    ("discretization.g_f=1", "discretization.g_f"),
    ("discretization.M=0", "discretization.M"),
    ("discretization.h=[0.3,0.5]", "does not divide"),
    ("airfoil.lower=[18,0]", "airfoil.lower/upper"),
    ("airfoil.upper=[10,5]", "airfoil.lower/upper"),
    ("agent.episodes_per_level=0", "agent.episodes_per_level"),
    ("num_seeds=0", "num_seeds"),
    ("num_envs=-2", "num_envs"),
    ("agent.q_init=nan", "agent.q_init"),
    ("evaluation.ceiling_runs=-1", "evaluation.ceiling_runs"),
    ("goal.band=0.000001", "holds no vertex"),
    ("goal.value=5.0", "outside the c_l range"),
    ("panel.n_panels=8", "panel.n_panels"),
    ("panel.n_panels=33", "panel.n_panels"),
    ("airfoil.upper=[45,5]", "thickness"),
    ("airfoil.camber_position=1.5", "camber_position"),
    # A plant that fails, before any learning: each line names the plant, the point, the output.
    (f"{FN}.returns_nan plant.outputs=[c_l]",
     "plant 'multires_q.testing.plants.returns_nan' returned nan for output 'c_l' at "
     "{'thickness': 10.0, 'camber': 2.5}"),
    (f"{FN}.wrong_shape plant.outputs=[c_l]", "returned shape (99, 2) for 99 points; expected "
                                              "(99, 1)"),
    (f"{FN}.raises plant.outputs=[c_l]", "raised RuntimeError: the solver diverged"),
    (f"{FN}.no_such_plant", "plant.target='multires_q.testing.plants.no_such_plant' cannot be "
                            "imported"),
    (f"{FN}.lift_like plant.outputs=[c_l] goal.value=3", "goal=3.0 is outside the c_l range"),
    ("goal.output=c_d", "goal.output must be an output of plant=panel ['c_l', 'c_m'], got 'c_d'"),
    (f"{FN}.UNIT_SQUARE airfoil.axes=[x,y] airfoil.lower=[0,0] airfoil.upper=[2,1] "
     "discretization.h=[0.5,0.5] goal.output=s goal.value=1",
     "airfoil.lower/upper: axis 'x' spans [0, 2], outside the bounds plant 'unit_square' "
     "declares, [0, 1]"),
]


# Through the whole command (Hydra's main, a fresh process): a setting checked by the schema, one
# that needs the level-1 table, and a size limit. The others go through the same function the
# command calls, in this process (`test_bad_input_..._in_process`).
BAD_INPUT_END_TO_END = {"discretization.g_f=0", "goal.value=5.0", "panel.n_panels=33"}


@pytest.mark.slow
@pytest.mark.parametrize(("override", "needle"),
                         [b for b in BAD_INPUT if b[0] in BAD_INPUT_END_TO_END])
def test_bad_input_gives_one_specific_line_before_any_work(override, needle, tmp_path,
                                                           panel_cache):
    proc = subprocess.run([*RUN, "experiment=smoke", override, f"hydra.run.dir={tmp_path}",
                           f"panel.cache_dir={panel_cache}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1, proc.stderr
    assert needle in lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "checkpoints").exists() and not (tmp_path / "summary.json").exists()


@pytest.mark.parametrize(("override", "needle"),
                         [b for b in BAD_INPUT if b[0] not in BAD_INPUT_END_TO_END])
def test_bad_input_gives_one_specific_line_before_any_work_in_process(override, needle, tmp_path,
                                                                      panel_cache, monkeypatch,
                                                                      capsys):
    """`cli.run_from_dictconfig`, what Hydra's main calls, on the composed config."""
    from hydra import compose, initialize_config_dir

    from multires_q.experiment import cli
    from multires_q.settings.schema import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name="config", overrides=[
            "experiment=smoke", *override.split(), f"panel.cache_dir={panel_cache}",
            "compile_cache_dir=null"])  # no process-wide cache switched on in this worker
    monkeypatch.setattr(cli, "configure_process", lambda: None)  # conftest did it (float64)
    with pytest.raises(SystemExit) as info:
        cli.run_from_dictconfig(cfg, tmp_path)
    assert info.value.code == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("multires_q: error:")]
    assert len(lines) == 1, err
    assert needle in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "checkpoints").exists() and not (tmp_path / "summary.json").exists()


@pytest.mark.parametrize(("override", "needle"), [("agent.episodes=5", "episodes"),
                                                   ("num_seeds=abc", "num_seeds")])
def test_unknown_keys_and_wrong_types_fail_with_hydras_message(override, needle, tmp_path):
    proc = subprocess.run([*RUN, override, f"hydra.run.dir={tmp_path}"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert needle in proc.stderr.splitlines()[0] or needle in proc.stderr.splitlines()[1]
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize("setting", ["hydra.run.dir", "-m hydra.sweep.dir", "panel.cache_dir",
                                     "compile_cache_dir"])
def test_a_folder_that_cannot_be_made_fails_before_any_work_naming_it(setting, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    flag, _, key = setting.rpartition(" ")
    args = [*([flag] if flag else []), "experiment=smoke", f"{key}={blocker}/sub"]
    if not key.startswith("hydra."):
        args.append(f"hydra.run.dir={tmp_path / 'run'}")
    proc = subprocess.run([*RUN, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q: error:")]
    assert lines == [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and key in lines[0] and f"{blocker} is not a directory" in lines[0]
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.slow
def test_a_full_disk_gives_one_line_naming_the_file_and_leaves_no_partial_file(panel_cache,
                                                                               tmp_path):
    """A file-size limit (RLIMIT_FSIZE; what a full disk looks like to a writer, portably)."""
    run_dir = tmp_path / "run"
    # Set in the child itself, then the run: writes past 10 kB fail with EFBIG, not SIGXFSZ.
    small_files = ("import resource, runpy, signal, sys\n"
                   "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
                   "resource.setrlimit(resource.RLIMIT_FSIZE, (10_000, 10_000))\n"
                   "sys.argv = sys.argv[1:]\n"
                   "runpy.run_path(sys.argv[0], run_name='__main__')\n")
    cmd = _cmd(run_dir, panel_cache)
    proc = subprocess.run([sys.executable, "-c", small_files, *cmd[1:]], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("multires_q:")]
    assert len(lines) == 1, proc.stderr[-3000:]
    assert re.fullmatch(rf"multires_q: error: cannot write {re.escape(str(run_dir))}/\S+: File "
                        r"too large \(.+ free on its file system\); nothing partial was left",
                        lines[0]), lines[0]
    assert not [p for p in run_dir.rglob(".*") if p.is_file() and ".hydra" not in p.parts]
    assert not (run_dir / "summary.json").exists()
