"""Cache folders only their user can write: the rule for what a run may load and execute.

Some caches hold programs a run executes (`xla.aot`'s pickled executables, JAX's compilation
cache). Whoever can write such a file could make the next run execute their code, so a file is
loaded only if neither it nor its directory can be written by another user: both are owned by
this process's user (`os.getuid()`), and neither has the group or the other write bit (even
where the group is the user's alone: who is in it is not checked). The directory counts because
whoever writes it can rename, delete and add files in it; a sticky world-writable directory
(mode 1777, as /tmp) counts as writable by others too: make a folder of your own inside it. The
directory's parents are not checked: a parent others can write lets them put a directory of
their own in its place, which is then refused as another user's, as is every file in it they
wrote. The folders this package creates are made mode 0700. On a platform without POSIX owners
(no `os.getuid`) nothing is refused.

Where a library call keeps its caches is one folder per user, not the working directory
(`user_cache_dir`); the command line keeps its own in `.cache/` beside its runs.
"""

from __future__ import annotations

import logging
import os
import stat
from pathlib import Path

log = logging.getLogger("multires_q")

_told: set[str] = set()  # the directories `log_once` has reported in this process

CACHE_ENV = "MULTIRES_Q_CACHE_DIR"  # the folder of a library call's caches, if set


def user_cache_dir() -> Path:
    """The per-user folder of a library call's caches (plant tables, compiled programs).

    ``$MULTIRES_Q_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/multires_q``, else
    ``~/.cache/multires_q`` (the XDG base-directory rule: a relative ``XDG_CACHE_HOME`` is
    ignored). Read at each call, so a change of the environment applies to the next one.
    """
    own = os.environ.get(CACHE_ENV)
    if own:
        return Path(own).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "multires_q"


class UntrustedPathError(OSError):
    """A cache file or directory that another user can write (the message says why)."""


def private_dir(path: str | os.PathLike) -> Path:
    """Create the directory `path` and its missing parents with mode 0700 (an existing one is
    left as it is); returns `path`."""
    path = Path(path)
    missing, folder = [], path
    while not os.path.lexists(folder):
        missing.append(folder)
        folder = folder.parent
    for folder in reversed(missing):
        try:
            os.mkdir(folder, 0o700)
        except FileExistsError:  # made meanwhile by another process: left as it is
            continue
        os.chmod(folder, 0o700)  # whatever the umask (mkdir's mode is masked by it)
    path.mkdir(exist_ok=True)  # raises if `path` exists but is no directory
    return path


def _stat_reason(path: Path, st: os.stat_result) -> str | None:
    """Why a file or directory with status `st` is not safe to load from, or None."""
    if not hasattr(os, "getuid"):
        return None
    if st.st_uid != os.getuid():
        return f"{path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    writers = [who for who, bit in (("group", stat.S_IWGRP), ("others", stat.S_IWOTH))
               if st.st_mode & bit]
    if writers:
        return (f"{path} is writable by {' and '.join(writers)} "
                f"(mode {stat.S_IMODE(st.st_mode):04o})")
    return None


def untrusted_reason(path: str | os.PathLike) -> str | None:
    """Why the file or directory `path` is not safe to load from (owned by another user, or
    writable by group or others; symbolic links followed), or None when it is."""
    path = Path(path)
    return _stat_reason(path, os.stat(path))


def read_trusted(path: str | os.PathLike) -> bytes:
    """The bytes of the file `path`, if it and its directory pass the module's rule; else
    raises UntrustedPathError saying why. The file is checked through the descriptor it is
    read from, so it cannot be swapped between the check and the read."""
    path = Path(path)
    reason = untrusted_reason(path.parent)
    with open(path, "rb") as f:
        reason = reason or _stat_reason(path, os.fstat(f.fileno()))
        if reason is not None:
            raise UntrustedPathError(reason)
        return f.read()


def log_once(directory: str | os.PathLike, message: str) -> None:
    """Log `message` (a refusal to use `directory` or a file in it) as a WARNING of the
    "multires_q" logger, the first time only for each directory in this process."""
    key = os.path.abspath(directory)
    if key in _told:
        return
    _told.add(key)
    log.warning("%s", message)
