"""Atomic writes: the target appears whole or not at all, with ordinary permissions."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil

import numpy as np
import pytest

from multires_q.core.errors import WriteError
from multires_q.core.io import (
    atomic_path,
    creatable_reason,
    free_space,
    remove_temporaries,
    save_npz,
    write_json,
)


def test_write_json_round_trips_and_leaves_no_temporary(tmp_path):
    write_json(tmp_path / "s.json", {"a": np.float32(0.5), "b": np.arange(3)})
    assert json.loads((tmp_path / "s.json").read_text()) == {"a": 0.5, "b": [0, 1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]
    # The permissions of a file written the ordinary way, by the OS, with this process's umask
    # (mkstemp alone would leave 0o600).
    (tmp_path / "ordinary.json").write_text("{}")
    ordinary = (tmp_path / "ordinary.json").stat().st_mode & 0o777
    assert (tmp_path / "s.json").stat().st_mode & 0o777 == ordinary


def test_a_failed_write_keeps_the_previous_file_intact(tmp_path):
    write_json(tmp_path / "s.json", {"ok": 1})
    with pytest.raises(ValueError):
        write_json(tmp_path / "s.json", {"bad": float("nan")})  # NaN is never written
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "s.json") as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert json.loads((tmp_path / "s.json").read_text()) == {"ok": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]


@pytest.mark.parametrize("compress", [False, True])
def test_save_npz_is_readable(tmp_path, compress):
    q = np.zeros((200, 4))
    save_npz(tmp_path / "q.npz", compress=compress, q=q)
    with np.load(tmp_path / "q.npz") as d:
        np.testing.assert_array_equal(d["q"], q)
    size = (tmp_path / "q.npz").stat().st_size
    assert (size < q.nbytes) == compress  # zeros compress; the default stores them as they are


def test_remove_temporaries_deletes_only_what_atomic_path_leaves(tmp_path):
    keep = ["summary.json", "q_tables.npz", ".hidden", "a.b.c"]
    for name in keep:
        (tmp_path / name).write_text("x")
    (tmp_path / ".hydra").mkdir()
    seen = []
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "level_1.npz", ".npz") as tmp:
        seen.append(tmp.name)
        raise RuntimeError("killed")  # atomic_path removes its temporary here ...
    # ... a SIGKILL does not: recreate what it would have left.
    (tmp_path / seen[0]).write_text("half")
    assert [p.name for p in remove_temporaries(tmp_path)] == seen
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*keep, ".hydra"])


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EFBIG])
def test_out_of_space_names_the_file_and_the_free_space_and_leaves_nothing(tmp_path, code):
    target = tmp_path / "summary.json"
    target.write_text("old")  # a previous complete file stays as it was
    with pytest.raises(WriteError) as info, atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise OSError(code, os.strerror(code))
    message = info.value.strerror
    assert message.startswith(f"cannot write {target}: {os.strerror(code)} (")
    assert message.endswith("free on its file system); nothing partial was left")
    assert re.search(r"\(\d+(\.\d)? (bytes|KiB|MiB|GiB) free", message), message
    assert info.value.errno == code
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
    assert target.read_text() == "old"


def test_other_os_errors_pass_through_unchanged(tmp_path):
    with pytest.raises(PermissionError), atomic_path(tmp_path / "x.json"):
        raise PermissionError(errno.EACCES, "denied")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(("free", "text"), [(512, "512 bytes"), (3 * 1024 + 512, "3.5 KiB"),
                                            (5 * 2**30, "5.0 GiB"), (3 * 2**40, "3072.0 GiB")])
def test_free_space_reads_in_binary_units(monkeypatch, tmp_path, free, text):
    monkeypatch.setattr(shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(0, 0, free))
    assert free_space(tmp_path) == text


def test_creatable_reason_names_the_file_in_the_way(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert creatable_reason(blocker / "run" / "deeper") == f"{blocker} is not a directory"
    assert creatable_reason(blocker) == f"{blocker} is not a directory"
    assert creatable_reason(tmp_path / "new" / "run") is None
    assert not (tmp_path / "new").exists()  # it creates nothing
