"""Caches that execute stay private: folders made 0700, and nothing loaded that another user
could have written (`multires_q.core.trust`)."""

from __future__ import annotations

import logging
import os
import stat

import jax
import pytest
from conftest import the_one_warning

from multires_q.core import trust
from multires_q.experiment import cli
from multires_q.xla import aot


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o000, 0o022, 0o277])
def test_a_folder_it_creates_is_private_whatever_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        made = trust.private_dir(tmp_path / "cache" / "jax")
    finally:
        os.umask(old)
    assert made == tmp_path / "cache" / "jax"
    assert _mode(made) == 0o700 and _mode(made.parent) == 0o700
    assert trust.untrusted_reason(made) is None


def test_a_folder_that_exists_is_left_as_it_is(tmp_path):
    (tmp_path / "old").mkdir()
    (tmp_path / "old").chmod(0o755)
    trust.private_dir(tmp_path / "old")
    assert _mode(tmp_path / "old") == 0o755
    assert trust.untrusted_reason(tmp_path / "old") is None  # readable by all, writable by us
    (tmp_path / "file").write_text("")
    with pytest.raises(FileExistsError):
        trust.private_dir(tmp_path / "file")


@pytest.mark.parametrize(("mode", "writers"), [(0o770, "group"), (0o703, "others"),
                                               (0o1777, "group and others")])
def test_a_folder_or_file_others_can_write_is_untrusted(tmp_path, mode, writers):
    for path in (tmp_path / "dir", tmp_path / "file"):
        path.mkdir() if path.name == "dir" else path.write_bytes(b"x")
        path.chmod(mode)
        assert trust.untrusted_reason(path) == (
            f"{path} is writable by {writers} (mode {mode:04o})")


def test_what_another_user_owns_is_untrusted_and_is_not_read(tmp_path, monkeypatch):
    (tmp_path / "exe").write_bytes(b"payload")
    assert trust.read_trusted(tmp_path / "exe") == b"payload"
    owner = os.stat(tmp_path).st_uid
    monkeypatch.setattr(os, "getuid", lambda: owner + 1)  # as seen by someone else
    assert trust.untrusted_reason(tmp_path) == (
        f"{tmp_path} is owned by uid {owner}, not by this user (uid {owner + 1})")
    with pytest.raises(trust.UntrustedPathError, match="owned by uid"):
        trust.read_trusted(tmp_path / "exe")


def test_a_file_in_a_folder_others_can_write_is_not_read(tmp_path):
    (tmp_path / "exe").write_bytes(b"payload")
    (tmp_path / "exe").chmod(0o600)
    tmp_path.chmod(0o777)
    with pytest.raises(trust.UntrustedPathError, match=f"{tmp_path} is writable by group"):
        trust.read_trusted(tmp_path / "exe")


def test_a_file_others_can_write_is_not_read_even_in_a_private_folder(tmp_path):
    (tmp_path / "exe").write_bytes(b"payload")
    (tmp_path / "exe").chmod(0o622)
    with pytest.raises(trust.UntrustedPathError, match="exe is writable by group and others"):
        trust.read_trusted(tmp_path / "exe")


def test_a_refusal_is_logged_once_per_folder(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="multires_q")
    for name in ("a", "b"):
        trust.log_once(tmp_path, f"not loading {tmp_path / name}")
    trust.log_once(tmp_path / "other", "not loading another folder's file")
    assert [r.getMessage() for r in caplog.records] == [
        f"not loading {tmp_path / 'a'}", "not loading another folder's file"]


def test_a_compilation_cache_others_can_write_is_not_enabled(tmp_path, monkeypatch, caplog):
    """JAX would run the executables it holds: one log line, and the run goes on uncached
    (neither JAX's cache nor the executables folder inside it)."""
    folder = tmp_path / "jax"
    folder.mkdir()
    folder.chmod(0o777)
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    caplog.set_level(logging.WARNING, logger="multires_q")
    before, was_enabled = jax.config.jax_compilation_cache_dir, aot.enabled()
    cli.enable_compilation_cache(str(folder))
    cli.enable_compilation_cache(str(folder))  # a second job in the process: no second line
    assert jax.config.jax_compilation_cache_dir == before != str(folder)
    assert "JAX_COMPILATION_CACHE_DIR" not in os.environ
    assert aot.enabled() == was_enabled and not (folder / "executables").exists()
    line = the_one_warning(caplog, folder)
    assert "writable by group and others (mode 0777)" in line
