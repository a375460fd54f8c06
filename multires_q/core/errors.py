"""Error types raised by eager validation (before any tracing or heavy work)."""

from __future__ import annotations


class ConfigError(ValueError):
    """A setting has an invalid value; the message names the setting and the value."""


class SizeLimitError(ConfigError):
    """A run that would exceed a size limit (`limits.*`): raised before the work it names."""


def one_line(err: BaseException) -> str:
    """`ClassName: message` of an exception on one line, for a log line about a recovered fault."""
    message = " ".join(str(err).split())
    return f"{type(err).__name__}: {message}" if message else type(err).__name__


class WriteError(OSError):
    """A file could not be written (disk full, quota, size limit); nothing partial was left.

    The message names the file, the reason and the space left on its file system.
    """
