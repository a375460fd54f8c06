"""The on-disk caches of compiled programs, for a whole process or for one call.

Two caches share one folder: JAX's persistent compilation cache (executables keyed by the
lowered program) and `xla.aot`'s executables in its ``executables/`` subfolder (keyed before
tracing, so a warm run neither traces nor lowers the big programs). The command line turns both
on for its process (`enable`, from `compile_cache_dir`); `multires_q.learn` for the length of
its call (`scope`), and puts the caller's JAX settings back on exit, so the caller's own
programs are neither read from nor written to it. The folder is created mode 0700; one another
user can write is not used (JAX runs what it holds, `core.trust`): the refusal is logged once
and the run goes on uncached, as it does when the folder cannot be created.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

from multires_q.core import trust
from multires_q.xla import aot

ENV = "JAX_COMPILATION_CACHE_DIR"  # JAX reads it at start: worker processes inherit the cache
_SETTINGS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


def usable_dir(path: str | os.PathLike) -> str | None:
    """`path`, absolute and created private, or None (logged once per folder) when another
    user can write it or it cannot be created."""
    path = str(Path(path).resolve())
    try:
        trust.private_dir(path)
        reason = trust.untrusted_reason(path)
    except OSError as err:
        reason = f"{err.strerror or err} ({err.filename or path})"
    if reason is not None:
        trust.log_once(path, f"not using the compilation cache {path}: {reason}; "
                             "running uncached")
        return None
    return path


def _switch_on(path: str) -> None:
    """Both caches in the usable folder `path`."""
    jax.config.update("jax_compilation_cache_dir", path)
    # Every program, however quick to compile: a warm run otherwise recompiles about a
    # hundred small eager ops (pads, stacks, casts).
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # And the big jitted programs before they are even traced (`xla.aot`): a warm run
    # otherwise spends about 4 s tracing and lowering programs to look them up here.
    aot.enable(Path(path) / "executables")


def enable(path: str | os.PathLike | None) -> None:
    """Both caches in `path` for the rest of this process (None or empty: neither)."""
    if not path:
        return
    path = usable_dir(path)
    if path is None:
        return
    os.environ.setdefault(ENV, path)
    _switch_on(path)


@contextlib.contextmanager
def scope(path: str | os.PathLike | None) -> Iterator[None]:
    """Both caches in `path` inside the block (None: neither; the caller's own settings apply).

    On exit the caller's JAX settings, `xla.aot`'s folder and the environment are as they were,
    and JAX reopens the caller's cache (or none) at its next compile: it opens a cache once,
    so it is reset on the way in (when the caller had another) and on the way out.
    """
    path = usable_dir(path) if path else None
    if path is None:
        yield
        return
    saved = {name: getattr(jax.config, name) for name in _SETTINGS}
    saved_aot, saved_env = aot.directory(), os.environ.get(ENV)
    if saved["jax_compilation_cache_dir"] not in (None, path):
        compilation_cache.reset_cache()
    try:
        if saved_env is None:
            os.environ[ENV] = path
        _switch_on(path)
        yield
    finally:
        for name, value in saved.items():
            jax.config.update(name, value)
        compilation_cache.reset_cache()
        aot.enable(saved_aot)
        if saved_env is None:
            os.environ.pop(ENV, None)
