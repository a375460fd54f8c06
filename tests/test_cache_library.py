"""What a library call keeps, and where: per-user caches (never the working folder, never the
real home in these tests), the caller's JAX settings put back, no table of a function's old
numbers, and no empty run directory left behind by a failure."""

from __future__ import annotations

import os
import tempfile

import jax
import jax.numpy as jnp
import pytest

import multires_q
from multires_q.core import trust
from multires_q.core.errors import ConfigError
from multires_q.plants.function import FunctionPlant
from multires_q.xla import aot, compile_cache

FAST = {"agent.episodes_per_level": 200, "agent.record_every": 100, "evaluation.runs": 50,
        "evaluation.ceiling_runs": 0}


def _sum_plant(k: float = 1.0, **kwargs) -> FunctionPlant:
    """k (x + y) on the unit square: 121 states at the default spacing (a tenth per axis)."""
    return FunctionPlant(lambda p: k * (p[:, 0] + p[:, 1]), [("x", 0, 1), ("y", 0, 1)], ["y"],
                         **kwargs)


def _jax_settings() -> tuple:
    return (jax.config.jax_compilation_cache_dir,
            jax.config.jax_persistent_cache_min_compile_time_secs, aot.directory(),
            os.environ.get(compile_cache.ENV))


@pytest.fixture
def home(tmp_path, monkeypatch):
    """XDG_CACHE_HOME, HOME, the working folder and the temporary folder, all in tmp_path."""
    for name in ("xdg", "home", "work", "tmp"):
        (tmp_path / name).mkdir()
    monkeypatch.delenv(trust.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path / "work")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))  # learn()'s run directory
    return tmp_path


def test_a_library_call_s_cache_folder_is_per_user(tmp_path, monkeypatch):
    monkeypatch.delenv(trust.CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert trust.user_cache_dir() == tmp_path / ".cache" / "multires_q"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # not absolute: ignored (XDG)
    assert trust.user_cache_dir() == tmp_path / ".cache" / "multires_q"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert trust.user_cache_dir() == tmp_path / "xdg" / "multires_q"
    monkeypatch.setenv(trust.CACHE_ENV, str(tmp_path / "mine"))
    assert trust.user_cache_dir() == tmp_path / "mine"


def test_learn_caches_per_user_and_puts_the_caller_s_jax_settings_back(home):
    before = _jax_settings()
    result = multires_q.learn(_sum_plant(identity="sum-v1"), goal=1.0, band=0.1, M=2, seeds=1,
                              **FAST)
    cache = home / "xdg" / "multires_q"
    assert list((cache / "panel").glob("plant-*.npz"))  # the tables, under its identity
    assert list((cache / "jax" / "executables").glob(f"*{aot.SUFFIX}"))  # aot's programs
    assert [p for p in (cache / "jax").iterdir() if p.name != "executables"]  # JAX's own
    assert list((home / "work").iterdir()) == []  # nothing in the working folder
    assert result.run_dir.parent == home / "tmp" and (result.run_dir / "summary.json").is_file()
    assert _jax_settings() == before


def test_learn_on_a_closure_made_again_learns_the_new_numbers(home):
    # Two lambdas with one source text, k = 1 and then k = 3: no identity, so no disk cache
    # to serve the first one's table to the second. compile_cache_dir=None makes no folder
    # (and the second call reuses the first one's programs: the same shapes).
    runs = [multires_q.learn(_sum_plant(k), goal=k, band=0.1 * k, M=2, seeds=1,
                             **{**FAST, "compile_cache_dir": None}) for k in (1.0, 3.0)]
    assert [r.levels[0].cl.max() for r in runs] == pytest.approx([2.0, 6.0], abs=1e-12)
    assert not (home / "xdg" / "multires_q").exists()


def _broken(points):
    raise RuntimeError("the solver diverged")


@pytest.mark.parametrize("failure", ["plant", "goal", "output", "cost"])
def test_a_failed_call_leaves_no_run_directory_it_made(failure, home):
    plant = FunctionPlant(_broken, [("x", 0, 1), ("y", 0, 1)], ["y"]) if failure == "plant" \
        else _sum_plant()
    args = {"goal": 1.0, "band": 0.1, "M": 2, "seeds": 1, **FAST}
    args.update({"goal": {"goal": 50.0}, "output": {"output": "nope"},
                 "cost": {"area_cost": "nope", "area_cap": 50}}.get(failure, {}))
    with pytest.raises(ConfigError):
        multires_q.learn(plant, **args)
    assert list((home / "tmp").iterdir()) == []
    made, existing = home / "runs" / "new", home / "runs" / "existing"
    existing.mkdir(parents=True)
    for run_dir in (made, existing):
        with pytest.raises(ConfigError):
            multires_q.learn(plant, run_dir=run_dir, **args)
    assert not made.exists()  # the folder it made goes; the caller's own stay
    assert existing.is_dir() and (home / "runs").is_dir()


def test_the_compile_cache_scope_keeps_the_caller_s_programs_out(tmp_path, monkeypatch):
    monkeypatch.delenv(compile_cache.ENV, raising=False)
    folder = tmp_path / "jax"
    before = _jax_settings()
    with compile_cache.scope(None):
        assert _jax_settings() == before
    with compile_cache.scope(folder):
        assert _jax_settings() == (str(folder), 0.0, folder / "executables", str(folder))
        jax.jit(lambda x: x * 3.0 + 1.0)(jnp.arange(3.0)).block_until_ready()
    kept = sorted(p.name for p in folder.iterdir())
    assert len(kept) > 1  # executables/ and the program compiled inside
    jax.jit(lambda x: x * 5.0 - 2.0)(jnp.arange(3.0)).block_until_ready()  # after: not kept
    assert sorted(p.name for p in folder.iterdir()) == kept
    assert _jax_settings() == before
