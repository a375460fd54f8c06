"""Atomic file output: a killed run never leaves a truncated summary, table or figure."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from multires_q.core import interrupt
from multires_q.core.errors import WriteError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_UMASK = os.umask(0)
os.umask(_UMASK)


# What a full disk, a quota or a file-size limit look like to a writer.
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's directory; rename it onto `path` on success.

    Out of space (a full disk, a quota, a file-size limit) raises `WriteError`, naming the file
    and the space left, once the temporary is removed: no partial file is left behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                   suffix=suffix or "".join(path.suffixes) or ".tmp")
        os.close(fd)
        yield Path(tmp)
        with open(tmp, "rb+") as f:  # flush to disk before the rename makes it visible
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; outputs are ordinary files
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError) and err.errno in _NO_SPACE:
            raise WriteError(err.errno, f"cannot write {path}: {err.strerror} "
                             f"({free_space(path.parent)} free on its file system); "
                             "nothing partial was left") from None
        raise


def free_space(directory: str | os.PathLike) -> str:
    """The space left on `directory`'s file system, for a message ('1.2 MiB')."""
    try:
        free = float(shutil.disk_usage(directory).free)
    except OSError:
        return "unknown space"
    if free < 1024:
        return f"{free:.0f} bytes"
    for unit in ("KiB", "MiB"):
        free /= 1024
        if free < 1024:
            return f"{free:.1f} {unit}"
    return f"{free / 1024:.1f} GiB"


def creatable_reason(directory: str | os.PathLike) -> str | None:
    """Why `directory` could not be created or written, or None; creates nothing.

    Checks the directory if it exists, else its nearest existing ancestor: a directory in which
    this process may create entries (`os.access`, which answers for root and read-only mounts).
    """
    directory = Path(directory).absolute()
    for parent in (directory, *directory.parents):
        if not parent.exists():
            continue
        if not parent.is_dir():
            return f"{parent} is not a directory"
        if not os.access(parent, os.W_OK | os.X_OK):
            return f"{parent} is not writable"
        return None
    return None


# atomic_path's temporaries: "." + target name + "." + mkstemp's 8 random characters + suffix.
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)*$")


def remove_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporaries a killed writer left in `directory` (not recursive).

    A SIGKILL between `mkstemp` and the rename leaves `.<name>.<random><suffix>` behind; the
    target itself is never half-written. Call this only where no other process is writing.
    """
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = [p for p in directory.iterdir() if p.is_file() and _TEMPORARY.match(p.name)]
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path: str | os.PathLike, data: Any, *, indent: int = 2) -> None:
    """Write `data` as JSON atomically (NaN/inf rejected: a wrong number is never written)."""
    text = json.dumps(data, indent=indent, default=_json_default, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n")


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def save_npz(path: str | os.PathLike, *, compress: bool = False, **arrays: npt.ArrayLike) -> None:
    """Write an .npz atomically; uncompressed by default.

    Q tables are float32 noise to zlib: the default level shrinks the paper run's tables
    from 28 to 18 MB but costs about a second per run, on the critical path of a warm run.
    """
    with atomic_path(path, suffix=".npz") as tmp:
        (np.savez_compressed if compress else np.savez)(tmp, **arrays)


def save_figure(fig: Figure, path: str | os.PathLike, **kwargs: Any) -> None:
    """Save a matplotlib figure atomically (each figure is a safe point to stop a run at)."""
    interrupt.check()
    suffix = Path(path).suffix
    with atomic_path(path, suffix=suffix) as tmp:
        fig.savefig(tmp, format=suffix.lstrip(".") or "png", **kwargs)
