"""The on-disk cache of compiled programs (`multires_q.xla.aot`): same bits, no trace on a hit."""

from __future__ import annotations

import logging
import stat
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import the_one_warning
from jax.experimental.compilation_cache import compilation_cache

from multires_q.core import rng
from multires_q.xla import aot

TRACES = []  # one entry per trace of `_draws` (its Python body runs only when traced)


class Scale(NamedTuple):
    factor: jax.Array
    shift: float


@aot.jit(static_argnames=("n",))
def _draws(keys, scale: Scale, x, n: int):
    TRACES.append(n)
    ks = jax.vmap(lambda k: jax.random.split(k, n))(keys).reshape(-1)
    u = jax.vmap(lambda k: jax.random.uniform(k, x.shape, x.dtype))(ks)
    return u.sum(0) * scale.factor + scale.shift + x


@pytest.fixture
def cache(tmp_path):
    # These tests count what aot compiles and loads. A persistent compilation cache left on in
    # this process (an in-process run of the command line's entry function turns it on, as
    # `configure_process` does for a run) serves programs that aot must then compile again
    # under their own name: the counts depend on which test ran before on this worker.
    cache_dir = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    compilation_cache.reset_cache()
    aot.enable(tmp_path / "executables")
    before = dict(aot.counts)
    yield tmp_path / "executables"
    aot.enable(None)
    aot.counts.update(before)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    compilation_cache.reset_cache()


def _args(size=4, dtype=jnp.float32):
    keys = rng.seed_keys([0, 1, 2])
    return keys, Scale(jnp.full(size, 2.0, dtype), 0.5), jnp.arange(size, dtype=dtype)


def _fresh_process():
    """What a new process sees: the files, not this process's traces or loaded programs."""
    jax.clear_caches()
    aot.enable(aot._state["dir"])


def test_a_cached_program_gives_jax_jits_bits_and_a_rerun_loads_it_without_tracing(cache):
    expected = np.asarray(jax.jit(_draws.__wrapped__, static_argnames="n")(*_args(), n=5))
    _fresh_process()
    TRACES.clear()
    first = np.asarray(_draws(*_args(), n=5))
    assert TRACES == [5] and len(list(cache.glob(f"*{aot.SUFFIX}"))) == 1
    np.testing.assert_array_equal(first, expected)
    assert np.asarray(_draws(*_args(), n=5)).tobytes() == first.tobytes()  # in memory
    _fresh_process()
    loads = aot.counts["loads"]
    again = np.asarray(_draws(*_args(), 5))  # static argument by position: the same program
    assert TRACES == [5] and aot.counts["loads"] == loads + 1
    np.testing.assert_array_equal(again, expected)


def test_another_static_value_shape_or_dtype_is_another_program(cache):
    compiles = aot.counts["compiles"]
    _draws(*_args(), n=5)
    _draws(*_args(), n=6)
    _draws(*_args(size=8), n=5)
    _draws(*_args(dtype=jnp.float64), n=5)
    _draws(*_args(), n=6)
    assert aot.counts["compiles"] == compiles + 4
    assert len(list(cache.glob(f"*{aot.SUFFIX}"))) == 4


def test_off_under_a_trace_or_with_an_opaque_static_it_is_plain_jit(cache, tmp_path):
    aot.enable(None)
    _draws(*_args(), n=3)
    assert list(cache.glob("*")) == []
    aot.enable(cache)
    outer = jax.jit(lambda keys, s, x: _draws(keys, s, x, n=3) * 2)  # traced inside another
    np.testing.assert_array_equal(np.asarray(outer(*_args())),
                                  2 * np.asarray(_draws.__wrapped__(*_args(), n=3)))
    assert list(cache.glob(f"*{aot.SUFFIX}")) == []

    @aot.jit(static_argnames=("f",))
    def apply(x, f):
        return f(x)

    bypass = aot.counts["bypass"]
    assert float(apply(jnp.float32(2.0), f=lambda v: v + 1)) == 3.0  # a function: not cached
    assert aot.counts["bypass"] == bypass + 1 and list(cache.glob(f"*{aot.SUFFIX}")) == []


def test_an_unreadable_file_is_compiled_again(cache):
    good = np.asarray(_draws(*_args(), n=4))
    (path,) = cache.glob(f"*{aot.SUFFIX}")
    path.write_bytes(b"truncated")
    _fresh_process()
    compiles = aot.counts["compiles"]
    np.testing.assert_array_equal(np.asarray(_draws(*_args(), n=4)), good)
    assert aot.counts["compiles"] == compiles + 1 and path.stat().st_size > 100


@pytest.mark.parametrize("mode", [0o770, 0o1777], ids=["group", "sticky-world"])
def test_a_program_in_a_folder_others_can_write_is_compiled_not_loaded(cache, caplog, mode):
    """Group-writable, or world-writable even with the sticky bit (as /tmp): not unpickled;
    compiled instead, the same bits, and one log line for the folder."""
    assert stat.S_IMODE(cache.stat().st_mode) == 0o700  # as `enable` created it
    expected = {n: np.asarray(_draws(*_args(), n=n)) for n in (4, 5)}
    paths = sorted(cache.glob(f"*{aot.SUFFIX}"))
    cache.chmod(mode)
    _fresh_process()
    caplog.set_level(logging.WARNING, logger="multires_q")
    loads, compiles = aot.counts["loads"], aot.counts["compiles"]
    for n, want in expected.items():
        np.testing.assert_array_equal(np.asarray(_draws(*_args(), n=n)), want)
    assert aot.counts["loads"] == loads and aot.counts["compiles"] == compiles + 2
    line = the_one_warning(caplog, "not loading executable")
    assert any(str(p) in line for p in paths) and f"(mode {mode:04o})" in line
    assert line.endswith("; compiling instead")
    cache.chmod(0o700)  # private again: the files it wrote (mode 0600) load
    _fresh_process()
    np.testing.assert_array_equal(np.asarray(_draws(*_args(), n=4)), expected[4])
    assert aot.counts["loads"] == loads + 1


def test_the_key_follows_the_package_source(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    before = aot.source_digest(tmp_path)
    (tmp_path / "a.py").write_text("x = 2\n")
    assert aot.source_digest(tmp_path) != before
    assert aot.source_digest() == aot.source_digest(aot.PACKAGE)


def test_the_source_digest_covers_the_whole_package_not_only_its_own_subpackage():
    """An edit anywhere in multires_q (a learner, not just xla/) must change every key."""
    import multires_q

    assert aot.PACKAGE == Path(multires_q.__file__).resolve().parent
    assert aot.PACKAGE / "learning" / "qlearning.py" in set(aot.PACKAGE.rglob("*.py"))


WALK = '''
import shutil, sys
from pathlib import Path
import jax, jax.numpy as jnp
from multires_q.experiment import cli
from multires_q.xla import aot

@aot.jit(static_argnames=("n",))
def walk(x, table, n):
    def body(c):
        i, v = c
        return i + 1, jnp.concatenate([v[1:], v[:1]]) * table[i % table.shape[0]] + v[:3].sum()
    return jax.lax.while_loop(lambda c: c[0] < n, body, (0, x))[1]

root = Path(sys.argv[1])
cli.enable_compilation_cache(str(root / "jax"))
if sys.argv[2] == "drop":  # the executables go, the compilation cache stays
    shutil.rmtree(root / "jax" / "executables")
    aot.enable(root / "jax" / "executables")
out = walk(jnp.arange(8.0), jnp.linspace(0.5, 1.5, 5), n=7)
print(out.tobytes().hex(), aot.counts["loads"], aot.counts["compiles"])
'''


def test_a_program_the_compilation_cache_serves_is_compiled_again_before_it_is_kept(tmp_path):
    """XLA:CPU cannot serialize an executable it deserialized (the copy misses its kernels),
    so an emptied executables folder beside a full compilation cache must not be refilled
    from it: the next process loads a file that runs and gives the same bits."""
    import subprocess
    import sys
    from pathlib import Path

    script = tmp_path / "walk.py"
    script.write_text(WALK)
    root = Path(__file__).resolve().parents[1]

    def run(mode):
        proc = subprocess.run([sys.executable, str(script), str(tmp_path), mode], cwd=root,
                              capture_output=True, text=True, timeout=300,
                              env={**__import__("os").environ, "PYTHONPATH": str(root)})
        assert proc.returncode == 0, proc.stderr[-2000:]
        bits, loads, compiles = proc.stdout.split()
        return bits, int(loads), int(compiles)

    first = run("keep")
    assert first[1:] == (0, 1)
    assert run("keep") == (first[0], 1, 0)
    dropped = run("drop")
    assert dropped[0] == first[0] and dropped[1] == 0  # compiled (twice: the cache served one)
    assert run("keep") == (first[0], 1, 0)  # what it kept loads and runs


def test_prune_keeps_the_most_recently_used_executables(tmp_path):
    import os

    for i in range(5):
        path = tmp_path / f"{i}{aot.SUFFIX}"
        path.write_bytes(b"x")
        os.utime(path, (1000 + i, 1000 + i))
    (tmp_path / "other.txt").write_text("not ours")
    assert aot.prune(tmp_path, keep=2) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"3{aot.SUFFIX}", f"4{aot.SUFFIX}",
                                                          "other.txt"]
