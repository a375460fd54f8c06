"""Compiled programs kept on disk, so a warm run neither traces, lowers nor compiles them.

JAX's persistent compilation cache (`compile_cache_dir`) is keyed by the lowered program, so
every run still traces each jitted function to a jaxpr and lowers it to StableHLO before it
can look the executable up: about 4 s of a warm default run, for programs that are the same
every time. `aot.jit(fun, static_argnames=...)` is `jax.jit` plus a second cache one step
earlier, keyed by what determines the program before tracing:

- the function (module and qualified name), its own source file and the package's source
  (`multires_q/**.py`),
- the static arguments' values (plain data only: numbers, strings, tuples, NamedTuples,
  frozen dataclasses; anything else is not cached),
- the dynamic arguments' tree structure, shapes, dtypes and weak types,
- the versions of JAX, jaxlib, NumPy, ml_dtypes and optax, the backend and its devices,
  XLA_FLAGS and the JAX settings that change a trace (x64, PRNG implementation, promotion,
  matmul precision, checks).

A hit loads the serialized executable (`jax.experimental.serialize_executable`): the same
compiled program the jit would have built, so the same bits. The cache is off until
`enable(dir)` (`xla.compile_cache` turns it on beside the compilation cache, in its
`executables/` folder: the CLI for its process, `learn` for its call); off, under a trace,
under `jax.disable_jit`, or on several devices, `aot.jit` is exactly `jax.jit`. Files are
written atomically; an unreadable one is ignored and rebuilt; `enable` keeps the `MAX_FILES`
most recently used (each edit of the package makes a new set). The folder is a code cache (its
files are unpickled and run): `enable` creates it mode 0700, and a file is loaded only if
neither it nor the folder can be written by another user (`core.trust`); otherwise it is
compiled, and the refusal logged once per folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import inspect
import logging
import os
import pickle
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from multires_q.core import trust

log = logging.getLogger("multires_q")

FORMAT = "multires_q-aot/v1"
SUFFIX = ".jexe"
MAX_FILES = 256  # executables kept in the folder (about 0.3 MB each), least recently used go
_DEPENDENCIES = ("jax", "jaxlib", "numpy", "ml_dtypes", "optax")  # what a trace runs through
_TRACE_SETTINGS = ("jax_enable_x64", "jax_default_prng_impl", "jax_threefry_partitionable",
                   "jax_numpy_rank_promotion", "jax_numpy_dtype_promotion",
                   "jax_default_matmul_precision", "jax_enable_checks", "jax_debug_nans",
                   "jax_debug_infs")

_lock = threading.Lock()
_thread = threading.local()  # cache_hits: the compilation cache's hits in this thread
_state = {"dir": None, "fingerprint": None}
_memory: dict[str, object] = {}  # key -> loaded jax.stages.Compiled
counts = {"hits": 0, "loads": 0, "compiles": 0, "bypass": 0}  # this process (tests, profile)


def _count_cache_hit(event: str, **kwargs) -> None:
    """Monitoring listener: count the compilation cache's hits per thread (it reports in the
    compiling thread)."""
    if event == "/jax/compilation_cache/cache_hits":
        _thread.cache_hits = getattr(_thread, "cache_hits", 0) + 1


def enable(path: str | os.PathLike | None) -> None:
    """Keep executables in `path` (created if missing); None turns the cache off."""
    with _lock:
        if not _state.get("listening"):
            from jax import monitoring

            monitoring.register_event_listener(_count_cache_hit)
            _state["listening"] = True
        _memory.clear()
        if path is None:
            _state["dir"] = None
            return
        trust.private_dir(path)
        _state["dir"] = Path(path)
        prune(Path(path))


def prune(folder: Path, keep: int = MAX_FILES) -> int:
    """Delete all but the `keep` most recently used executables in `folder` (every edit of
    the package makes a new set); returns how many went. A load marks a file as used."""
    files = []
    for path in folder.glob(f"*{SUFFIX}"):
        try:
            files.append((path.stat().st_mtime, path))
        except OSError:  # removed meanwhile by another process
            continue
    files.sort(reverse=True)
    for _, path in files[keep:]:
        with contextlib.suppress(OSError):
            path.unlink()
    return max(0, len(files) - keep)


def enabled() -> bool:
    """Whether `aot.jit` functions read and write the on-disk cache."""
    return _state["dir"] is not None


def directory() -> Path | None:
    """The folder `enable` set (None: the cache is off), so a scope can put it back."""
    return _state["dir"]


PACKAGE = Path(__file__).resolve().parents[1]  # the whole package, not this subpackage


def source_digest(root: Path = PACKAGE) -> str:
    """sha256 of every .py file of the package (paths and bytes, in sorted order)."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _fingerprint() -> str:
    """What every key shares: format, source, versions, backend, devices, flags, settings."""
    if _state["fingerprint"] is None:
        from importlib import metadata

        devices = jax.devices()
        parts = [FORMAT, source_digest(), jax.default_backend(), str(len(devices)),
                 devices[0].device_kind, os.environ.get("XLA_FLAGS", "")]
        for name in _DEPENDENCIES:
            try:
                parts.append(f"{name}=={metadata.version(name)}")
            except metadata.PackageNotFoundError:
                parts.append(f"{name} absent")
        parts += [f"{name}={getattr(jax.config, name, None)!r}" for name in _TRACE_SETTINGS]
        _state["fingerprint"] = hashlib.sha256("\n".join(parts).encode()).hexdigest()
    return _state["fingerprint"]


def _static_repr(value) -> str | None:
    """A repr that determines `value` completely, or None if it may not (then: no cache)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return f"{type(value).__name__}:{value!r}"
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return f"{type(value).__name__}:{value.item()!r}"
    if isinstance(value, tuple) and not hasattr(value, "_fields"):
        parts = [_static_repr(v) for v in value]
        return None if None in parts else "(" + ",".join(parts) + ")"
    if isinstance(value, tuple):  # NamedTuple: its class and fields
        fields = {k: getattr(value, k) for k in value._fields}
    elif dataclasses.is_dataclass(value) and not isinstance(value, type) and \
            type(value).__dataclass_params__.frozen:
        fields = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    else:
        return None
    parts = {k: _static_repr(v) for k, v in fields.items()}
    if None in parts.values():
        return None
    cls = type(value)
    return f"{cls.__module__}.{cls.__qualname__}" + repr(sorted(parts.items()))


def _leaf_repr(leaf) -> str | None:
    """Shape, dtype and weak type of a dynamic leaf; None for a tracer or an unknown type."""
    if isinstance(leaf, jax.core.Tracer):
        return None
    if isinstance(leaf, jax.Array):  # typed PRNG keys included
        aval = jax.typeof(leaf)
        return f"{aval.shape}{aval.dtype}{'w' if aval.weak_type else ''}"
    if isinstance(leaf, np.ndarray) or isinstance(leaf, np.generic):
        return f"np{leaf.shape}{leaf.dtype}"
    if isinstance(leaf, (bool, int, float, complex)):
        return f"py:{type(leaf).__name__}"
    return None


class CachedJit:
    """`jax.jit(fun, static_argnames=...)` with its executables cached on disk (see module)."""

    def __init__(self, fun: Callable[..., Any], static_argnames: tuple[str, ...]) -> None:
        self._fun = fun
        self._jitted = jax.jit(fun, static_argnames=static_argnames)
        self._static = frozenset(static_argnames)
        self._signature = inspect.signature(fun)
        self._plain = all(p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
                          for p in self._signature.parameters.values())  # no *args, **kwargs
        self._name = f"{fun.__module__}.{fun.__qualname__}"
        self._source = None  # sha256 of the file defining fun (outside the package too)
        functools.update_wrapper(self, fun)

    def __getattr__(self, name: str) -> Any:  # lower, trace, eval_shape, _cache_size, ...
        return getattr(self._jitted, name)

    def _split(self, args, kwargs):
        """(key, dynamic args, dynamic kwargs), or None when this call is not cached."""
        bound = self._signature.bind(*args, **kwargs)
        bound.apply_defaults()
        statics = []
        for name in sorted(self._static):
            r = _static_repr(bound.arguments.get(name))
            if r is None:
                return None
            statics.append(f"{name}={r}")
        params = list(self._signature.parameters)
        dyn_args = tuple(a for i, a in enumerate(args) if params[i] not in self._static)
        dyn_kwargs = {k: v for k, v in kwargs.items() if k not in self._static}
        leaves, tree = jax.tree.flatten((dyn_args, dyn_kwargs))
        shapes = [_leaf_repr(x) for x in leaves]
        if None in shapes:
            return None
        if self._source is None:
            source = inspect.getsourcefile(self._fun)
            self._source = hashlib.sha256(Path(source).read_bytes()).hexdigest()
        text = "\n".join([_fingerprint(), self._name, self._source, *statics, str(tree),
                          *shapes])
        return hashlib.sha256(text.encode()).hexdigest(), dyn_args, dyn_kwargs

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        split = None
        if (enabled() and self._plain and not jax.config.jax_disable_jit
                and len(jax.devices()) == 1):
            split = self._split(args, kwargs)
        if split is None:
            counts["bypass"] += enabled()
            return self._jitted(*args, **kwargs)
        key, dyn_args, dyn_kwargs = split
        compiled = _memory.get(key)
        if compiled is None:
            compiled = self._load_or_compile(key, args, kwargs)
        else:
            counts["hits"] += 1
        return compiled(*dyn_args, **dyn_kwargs)

    def _renamed(self, tag: str):
        """`jax.jit` of the function under the name `<name>_aot_<tag>` (same signature)."""

        def fun(*args: Any, **kwargs: Any) -> Any:
            return self._fun(*args, **kwargs)

        functools.update_wrapper(fun, self._fun)  # __wrapped__: the static arguments' names
        fun.__name__ = fun.__qualname__ = f"{self._fun.__name__}_aot_{tag}"
        return jax.jit(fun, static_argnames=tuple(self._static))

    def _load_or_compile(self, key: str, args, kwargs):
        from jax.experimental import serialize_executable

        path = _state["dir"] / f"{key}{SUFFIX}"
        compiled = None
        if path.is_file():
            try:
                data = _read_trusted(path)
                if data is not None:
                    payload, in_tree, out_tree = pickle.loads(data)
                    compiled = serialize_executable.deserialize_and_load(payload, in_tree,
                                                                         out_tree)
                    counts["loads"] += 1
                    with contextlib.suppress(OSError):
                        os.utime(path)  # used: `prune` keeps the most recently used
            except Exception as err:  # truncated, corrupt, another jaxlib: rebuild it
                log.warning("aot: ignoring unreadable %s (%r); compiling again", path, err)
        if compiled is None:
            # XLA:CPU cannot serialize again an executable it deserialized (the copy misses
            # its kernels: "Function wrapped_slice not found" when run), so the program must
            # be compiled here, not loaded from the compilation cache: it is lowered under a
            # name of its own (the cache's key includes the name; the code is the same), and
            # if the cache served that name all the same (this folder was emptied, the
            # compilation cache kept), once more under a name no cache has seen.
            for attempt in (key[:12], f"{key[:12]}_{os.urandom(4).hex()}"):
                hits = _thread.__dict__.setdefault("cache_hits", 0)
                compiled = self._renamed(attempt).lower(*args, **kwargs).compile()
                counts["compiles"] += 1
                if _thread.cache_hits == hits:  # compiled in this process: serializable
                    try:
                        _write_atomic(path,
                                      pickle.dumps(serialize_executable.serialize(compiled)))
                    except Exception as err:  # noqa: BLE001  an unwritable cache is no cache
                        log.warning("aot: could not write %s (%r)", path, err)
                    break
        with _lock:
            _memory[key] = compiled
        return compiled


def jit(fun: Callable[..., Any] | None = None, *, static_argnames: tuple[str, ...] | str = ()
        ) -> CachedJit | Callable[[Callable[..., Any]], CachedJit]:
    """`jax.jit` whose executables outlive the process (a decorator; see the module)."""
    if isinstance(static_argnames, str):
        static_argnames = (static_argnames,)
    if fun is None:
        return functools.partial(jit, static_argnames=tuple(static_argnames))
    return CachedJit(fun, tuple(static_argnames))


def _read_trusted(path: Path) -> bytes | None:
    """The bytes of the executable `path`, or None (logged once per folder) when another user
    could have written it or its folder."""
    try:
        return trust.read_trusted(path)
    except trust.UntrustedPathError as err:
        trust.log_once(path.parent, f"not loading executable {path}: {err}; compiling instead")
        return None


def _write_atomic(path: Path, data: bytes) -> None:
    """Write bytes via a temporary file in the same folder and os.replace."""
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=SUFFIX, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
