"""Fixtures shared by the test modules: float64 on, a panel cache per session, toy levels,
and the tolerance of a Monte Carlo estimate against its exact value."""

from __future__ import annotations

import logging
import math
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path
from typing import NamedTuple

import jax

# The test processes compute as the command line does (float64 on: the golden numbers), which
# importing the package no longer does for them; the tests' dtypes stay explicit.
jax.config.update("jax_enable_x64", True)
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from multires_q.discretization.grid import LEAVES_DOMAIN, GridLevel  # noqa: E402
from multires_q.learning import level_env  # noqa: E402

# A Monte Carlo fraction of n runs is checked at its exact value p +- 4.5 standard errors
# sqrt(p (1 - p) / n): a correct estimator fails about 7e-6 of the time (two-sided normal
# tail at 4.5; where n p (1 - p) is small the skewed binomial tail is heavier, e.g. 6e-5 at
# p = 0.986 with 500 runs), so a harmless change of key does not fail the test; choose n so
# that the band (4.5 sqrt(p (1 - p) / n)) is narrower than the errors the test should catch.
MC_STANDARD_ERRORS = 4.5


def assert_near_exact(estimate: float, exact: float, runs: int,
                      k: float = MC_STANDARD_ERRORS) -> None:
    """|estimate - exact| <= k standard errors of a `runs`-run success fraction at `exact`."""
    assert 0.0 < exact < 1.0, f"exact {exact} has no spread: compare the estimate with it exactly"
    se = math.sqrt(exact * (1.0 - exact) / runs)
    assert abs(float(estimate) - exact) <= k * se, (
        f"Monte Carlo {float(estimate):.6f} is {abs(float(estimate) - exact) / se:.2f} "
        f"standard errors from the exact {exact:.6f} (runs={runs}, allowed {k})")


def grid_neighbors(nx: int, ny: int, x_exit: int = LEAVES_DOMAIN, y_exit: int = LEAVES_DOMAIN):
    """Neighbour table of an nx x ny box (vertex i*ny + j at lattice (i, j)), written by hand.

    Action 0/1 = +/-1 along x, 2/3 = +/-1 along y; a step off the box along x gives `x_exit`,
    along y `y_exit` (LEAVES_DOMAIN or LEAVES_REGION).

    Returns:
      (ij int[S, 2] lattice coordinates, neighbours int32[S, 4]).
    """
    ij = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2)
    nb = np.empty((nx * ny, 4), np.int32)
    for axis, exit_code in ((0, x_exit), (1, y_exit)):
        for k, sign in enumerate((1, -1)):
            t = ij.copy()
            t[:, axis] += sign
            inside = (t[:, 0] >= 0) & (t[:, 0] < nx) & (t[:, 1] >= 0) & (t[:, 1] < ny)
            nb[:, 2 * axis + k] = np.where(inside, t[:, 0] * ny + t[:, 1], exit_code)
    return ij, nb


def box_level(nx: int, ny: int, goal_row: int, goal_value: float = 1.0):
    """A box level whose c_l rises linearly along y to `goal_value` on the pseudo-goal row.

    Returns:
      (LevelTables, ij lattice coordinates).
    """
    ij, nb = grid_neighbors(nx, ny)
    cl = goal_value * ij[:, 1] / goal_row
    return level_env.make_tables(cl, ij[:, 1] == goal_row, np.ones(nx * ny, bool), nb), ij


def toward(ij_y, goal_y, num_states: int, reverse: bool = False):
    """A Q table [S, 4] preferring the step along y toward (reversed: away from) goal_y."""
    up, down = 2, 3  # actions +h_2, -h_2 (the second axis)
    q = np.zeros((num_states, 4), np.float32)
    below = ij_y < goal_y
    if reverse:
        below = ~below
    q[below, up] = 1.0
    q[~below, down] = 1.0
    return q


def chain_level(length: int):
    """1-D chain 0..L-1 (action 0 = +1, action 1 = -1), goal at the right end, c_l = i / (L-1)."""
    idx = np.arange(length)
    right = np.where(idx + 1 < length, idx + 1, LEAVES_DOMAIN)
    neighbors = np.stack([right, np.where(idx > 0, idx - 1, LEAVES_DOMAIN)], 1).astype(np.int32)
    return level_env.make_tables(idx / (length - 1), idx == length - 1, np.ones(length, bool),
                                 neighbors)


def continuous_chain():
    """The continuous task on x in [0, 1] in steps of 0.1, c_l = x, goal c_l = 1 (the right
    end), band 0.01, 30-step cap: 'always +' wins. (env, params)."""
    import multires_q.envs as envs
    from multires_q.discretization.grid import GridLevel
    from multires_q.envs import gymnax_env

    grid = GridLevel((0.0,), (1.0,), (0.1,))
    lift = envs.lift_grid(grid, grid.vertices()[:, 0])
    params = gymnax_env.ShapeParams(goal=1.0, goal_band=0.01, boundary_penalty=0.0,
                                    max_steps_in_episode=30)
    env = gymnax_env.ContinuousAirfoil((0.0,), (1.0,), (0.1,),
                                       lambda x: envs.interpolate(lift, x), params)
    return env, params


def trained_two_seeds_alone_and_batched(train, p):
    """(keys, batch): `train` (a PureJaxRL-style `train(key, params)`) on 2 seeds vmapped,
    checked to give seed 1's snapshots as seed 1 trained alone."""
    import jax

    keys = jax.random.split(jax.random.key(0), 2)
    batch = jax.jit(jax.vmap(train, in_axes=(0, None)))(keys, p)
    alone = jax.jit(train)(keys[1], p)
    jax.tree.map(lambda b, a: np.testing.assert_allclose(np.asarray(b)[1], np.asarray(a),
                                                         rtol=1e-5, atol=1e-6),
                 batch.snapshots, alone.snapshots)
    return keys, batch


def the_one_warning(caplog, path) -> str:
    """The one WARNING line of the "multires_q" logger in `caplog`, checked to name `path`."""
    lines = [r.getMessage() for r in caplog.records
             if r.name == "multires_q" and r.levelno == logging.WARNING]
    assert len(lines) == 1, lines
    assert str(path) in lines[0], lines[0]
    return lines[0]


# Modules whose fixtures run whole experiments: with `pytest -n` (make test) each group stays
# on one worker, so its fixtures run once; every other test is scheduled on its own.
# The tracker tests and two notebooks (marked in test_notebooks) read the sweep of test_sweeps
# (a session fixture), so they share its worker.
WORKER_GROUPS = {"test_dqn": "dqn", "test_ndim": "ndim", "test_operational": "operational",
                 "test_reliability": "reliability", "test_run": "run", "test_golden": "golden",
                 "test_sweeps": "sweep", "test_tracker": "sweep"}


# Scheduled first (xdist hands out work in collection order): the long groups and the longest
# single tests start while the many short tests are left to fill both workers at the end.
SCHEDULED_FIRST = ("sweep", "reliability", "test_notebooks", "dqn", "run", "ndim", "operational",
                   "golden", "test_kernels")


def pytest_collection_modifyitems(config, items):
    """Group the tests of WORKER_GROUPS for `--dist loadgroup`; the long ones first."""
    def rank(item) -> int:
        module = item.module.__name__.rpartition(".")[2]
        key = WORKER_GROUPS.get(module, module)
        return SCHEDULED_FIRST.index(key) if key in SCHEDULED_FIRST else len(SCHEDULED_FIRST)

    for item in items:
        module = item.module.__name__.rpartition(".")[2]
        if module in WORKER_GROUPS:
            item.add_marker(pytest.mark.xdist_group(WORKER_GROUPS[module]))
    items.sort(key=rank)  # stable: each module's tests keep their order


@pytest.fixture(scope="session")
def toy():
    """Builders of small hand-made levels: `toy.box_level(...)`, `toy.chain_level(...)`, ..."""
    return types.SimpleNamespace(grid_neighbors=grid_neighbors, box_level=box_level,
                                 chain_level=chain_level, toward=toward)


@pytest.fixture(scope="session")
def paper_agent():
    """The paper's learning parameters (Eq. 1, epsilon schedule), from the config's defaults."""
    from multires_q.settings import adapter, schema

    return adapter.learner_settings(schema.Config()).agent


@pytest.fixture(scope="session")
def panel_cache(tmp_path_factory, worker_id):
    """One lift-table cache for every run a test session starts, shared by the xdist workers
    (tables are keyed exactly and written atomically, so a table one worker made is the table
    the other would make; the second reads it instead of solving it again)."""
    if worker_id == "master":
        return tmp_path_factory.mktemp("panel_cache")
    shared = tmp_path_factory.getbasetemp().parent / "panel_cache"
    shared.mkdir(exist_ok=True)
    return shared


@st.composite
def grids_and_steps(draw, max_ndim=4, max_steps=6):
    """Random N-D grids with float spacings that are not exact in binary, and the steps n_i
    each axis was drawn with (upper_i = lower_i + n_i h_i), known without asking the grid."""
    ndim = draw(st.integers(1, max_ndim))
    lower, upper, h, steps = [], [], [], []
    for _ in range(ndim):
        lo = draw(st.integers(-20, 20)) * 0.1
        hh = draw(st.sampled_from([0.5, 0.1, 0.02, 0.3, 0.045, 1.0 / 3.0]))
        n = draw(st.integers(1, max_steps))
        lower.append(lo)
        upper.append(lo + n * hh)
        h.append(hh)
        steps.append(n)
    return GridLevel(tuple(lower), tuple(upper), tuple(h)), tuple(steps)


# ---- the smoke sweep shared by tests/test_sweeps.py and the notebook tests ---------------------
RUN = ROOT / "experiments" / "run.py"
TINY = ["experiment=smoke", "progress=false", "num_seeds=1", "evaluation.runs=32"]
GF_SWEEP = "discretization.g_f=0.5,0.25"
TIMEOUT_S = 300


def run_env() -> dict:
    """The environment of an entry-point subprocess (hash seed fixed, Hydra's full errors)."""
    return dict(os.environ, PYTHONHASHSEED="0", HYDRA_FULL_ERROR="1")


def run_py(*args: str, cwd: Path, script: Path = RUN) -> subprocess.CompletedProcess:
    """Run an entry-point script as a user would; fail with its output if it fails."""
    proc = subprocess.run([sys.executable, str(script), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=TIMEOUT_S, env=run_env())
    if proc.returncode != 0:
        raise AssertionError(f"{script.name} {' '.join(args)} failed ({proc.returncode}):\n"
                             f"{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


def mlflow_runs(store_dir: Path) -> dict[str, list]:
    """experiment name -> its MLflow runs, read back from `store_dir/mlflow.db` by MLflow itself."""
    from mlflow import MlflowClient

    client = MlflowClient(f"sqlite:///{store_dir / 'mlflow.db'}")
    return {e.name: client.search_runs([e.experiment_id]) for e in client.search_experiments()
            if e.name != "Default"}  # MLflow's own, always empty here


def tensorboard_scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value), ...] of the event files in `log_dir`, read by TensorBoard itself."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(log_dir))
    events.Reload()
    return {tag: [(e.step, e.value) for e in events.Scalars(tag)]
            for tag in events.Tags()["scalars"]}


class Sweep(NamedTuple):
    """A basic-launcher sweep that was killed after its first job and then restarted."""

    dir: Path
    interrupted_log: str
    first_summary: Path
    first_bytes: bytes
    first_mtime_ns: int
    restart: subprocess.CompletedProcess


@pytest.fixture(scope="session")
def sweep_workdir(tmp_path_factory) -> Path:
    """The working directory of the sweeps (their relative panel cache lands there)."""
    return tmp_path_factory.mktemp("sweeps")


@pytest.fixture(scope="session")
def sweep(sweep_workdir: Path) -> Sweep:
    """Start a 2-job sweep, SIGKILL it once the first job has ended, rerun the same command.

    One per session: tests/test_sweeps.py checks it (its progress lines too),
    tests/test_tracker.py its MLflow runs (`tracker=mlflow`, which changes no result), and the
    notebook tests read it (notebook 03 aggregates it, 02 draws its g_f = 0.5 job), so it is
    not run again.
    """
    from multires_q.reporting import aggregate

    sweep_dir = sweep_workdir / "basic"
    args = ["-m", GF_SWEEP, *TINY, "tracker=mlflow", f"hydra.sweep.dir={sweep_dir}"]
    log_path = sweep_workdir / "interrupted.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, str(RUN), *args], cwd=sweep_workdir, stdout=log,
                                stderr=subprocess.STDOUT, env=run_env(), start_new_session=True)
        deadline = time.monotonic() + TIMEOUT_S
        try:  # the first job has ended (and was tracked) once it says so
            while "multires_q: sweep 1/2 done" not in log_path.read_text():
                if proc.poll() is not None:
                    raise AssertionError(f"sweep ended ({proc.returncode}) before it could be "
                                         f"interrupted:\n{log_path.read_text()[-4000:]}")
                if time.monotonic() > deadline:
                    raise AssertionError(f"no job finished in {TIMEOUT_S} s")
                time.sleep(0.1)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)  # the whole group, panel workers included
            proc.wait()
    done = aggregate.summary_paths(sweep_dir)
    assert len(done) == 1, f"expected the sweep to be killed during its second job, got {done}"
    first = done[0]
    first_bytes, first_mtime_ns = first.read_bytes(), first.stat().st_mtime_ns
    restart = run_py(*args, cwd=sweep_workdir)
    return Sweep(sweep_dir, log_path.read_text(), first, first_bytes, first_mtime_ns, restart)
