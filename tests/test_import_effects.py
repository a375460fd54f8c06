"""Importing multires_q changes nothing in the user's process; float64 is scoped where needed.

Each check runs in a fresh interpreter (this test session turns float64 on in conftest), so it
sees the process exactly as a user's Flax/PPO script would.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_fresh(code: str, tmp_path: Path, timeout: int = 240) -> dict:
    """Run `code` in a new interpreter (cwd tmp_path) and return the JSON it prints last."""
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("x64", [False, True], ids=["float32-user", "float64-user"])
def test_importing_the_package_and_its_environments_leaves_the_process_as_it_was(x64, tmp_path):
    got = run_fresh(f"""
import json, sys
import jax
jax.config.update("jax_enable_x64", {x64})
import matplotlib
backend = matplotlib.rcParams._get_backend_or_none()
import multires_q
pyplot_after_package = "matplotlib.pyplot" in sys.modules
import multires_q.envs  # gymnax's own registry imports pyplot (its bsuite envs), not the backend
from multires_q.aero import pool
from multires_q.reporting import sweep_progress, tracker  # the trackers load only when used
print(json.dumps({{
    "x64": bool(jax.config.jax_enable_x64),
    "backend_unchanged": matplotlib.rcParams._get_backend_or_none() == backend,
    "pyplot_imported": pyplot_after_package,
    "package_is_real": getattr(sys.modules["multires_q"], "__file__", None) is not None,
    "loaded": sorted(m for m in sys.modules if m.startswith("multires_q.")),
    "trackers": sorted(m for m in ("mlflow", "tensorboard") if m in sys.modules),
}}))
""", tmp_path)
    assert got["x64"] is x64
    assert got["backend_unchanged"] and not got["pyplot_imported"]
    assert got["package_is_real"]
    assert got["trackers"] == []
    # The lazy __init__ loads no learner, driver or experiment module for an envs import.
    assert not [m for m in got["loaded"] if m.startswith(("multires_q.drivers",
                                                          "multires_q.experiment"))]


def test_a_table_computed_from_a_float32_process_is_the_float64_table(tmp_path):
    code = """
import json
import jax
jax.config.update("jax_enable_x64", {x64})
from multires_q.aero.panel import lift_coefficient
cl = lift_coefficient([10.0, 12.0, 18.0], [0.0, 2.0, 4.5], 0.4, [0.0, 1.0, -2.0])
print(json.dumps({{"cl": cl.tolist(), "dtype": str(cl.dtype),
                   "x64_after": bool(jax.config.jax_enable_x64)}}))
"""
    in_float32 = run_fresh(code.format(x64=False), tmp_path)
    in_float64 = run_fresh(code.format(x64=True), tmp_path)
    assert in_float32["dtype"] == "float64" and in_float32["x64_after"] is False
    assert in_float32["cl"] == in_float64["cl"]  # bit for bit (JSON keeps every digit)


def test_the_solver_kernel_refuses_to_trace_in_float32_and_says_how_to_enable_it(tmp_path):
    got = run_fresh("""
import json
import jax
from multires_q.aero import solver
from multires_q.core.errors import ConfigError
try:
    jax.jit(solver.solve_airfoil, static_argnames=("n_panels",))(12.0, 2.0, 0.4, 0.0,
                                                                   n_panels=32)
    message = None
except ConfigError as err:
    message = str(err)
with jax.enable_x64(True):  # the scope the message names works
    cl = float(jax.jit(solver.solve_airfoil, static_argnames=("n_panels",))(
        12.0, 2.0, 0.4, 0.0, n_panels=32).cl)
print(json.dumps({"message": message, "cl": cl}))
""", tmp_path)
    assert "needs float64" in got["message"] and "jax_enable_x64" in got["message"]
    assert "multires_q.float64()" in got["message"]
    assert 0.2 < got["cl"] < 0.3  # NACA 2412 at 0 deg, 32 panels


def test_the_environments_step_in_a_float32_process(tmp_path):
    got = run_fresh("""
import json, warnings
import jax
import jax.numpy as jnp
import numpy as np
import gymnasium
import multires_q.envs as envs
from multires_q.plants.panel import PanelPlant
# A cheap stand-in for the panel table: this test is about dtypes, not c_l.
PanelPlant.lift = lambda self, full, direct=False: (
    0.115 * np.asarray(full)[:, 1] + 0.002 * (np.asarray(full)[:, 0] - 14.0))
out = {}
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for name in ("MorphingAirfoil-v0", "MorphingAirfoilContinuous-v0"):
        env, params = envs.make(name)
        obs, state = jax.jit(env.reset)(jax.random.key(0), params)
        step = jax.jit(env.step)
        for t in range(5):
            obs, state, reward, done, info = step(jax.random.key(t), state, 1, params)[:5]
        out[name] = [str(jnp.asarray(obs).dtype), str(jnp.asarray(reward).dtype)]
    genv = gymnasium.make("multires_q/MorphingAirfoilContinuous-v0")
    gobs, _ = genv.reset(seed=0)
    gobs = genv.step(2)[0]
    out["gymnasium"] = [str(np.asarray(gobs).dtype)]
out["x64"] = bool(jax.config.jax_enable_x64)
out["float64_warnings"] = [str(w.message) for w in caught if "float64" in str(w.message)]
print(json.dumps(out))
""", tmp_path)
    assert got["x64"] is False and got["float64_warnings"] == []
    assert got["MorphingAirfoil-v0"][1] == "float32"
    assert got["MorphingAirfoilContinuous-v0"] == ["float32", "float32"]
    assert got["gymnasium"] == ["float32"]
