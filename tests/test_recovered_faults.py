"""A recovered fault is one log line (the file, what was wrong, what the run does), not a
Python warning with a source excerpt."""

from __future__ import annotations

import logging
import warnings

from conftest import the_one_warning

from multires_q.drivers import training
from multires_q.experiment import provenance
from multires_q.settings import schema


def test_a_truncated_checkpoint_is_one_log_line_and_its_level_is_retrained(tmp_path, caplog):
    path = training.checkpoint_path(tmp_path, "level_2")
    path.parent.mkdir()
    path.write_bytes(b"PK\x03\x04 cut short")
    caplog.set_level(logging.WARNING, logger="multires_q")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert training.load_checkpoint(path, "fingerprint") is None
    line = the_one_warning(caplog, path)
    assert "unreadable" in line and line.endswith("; retraining level_2") and "\n" not in line


def test_an_unreadable_run_config_is_one_log_line_and_a_fresh_run(tmp_path, caplog):
    (tmp_path / "run_config.json").write_text('{"fingerprint": ')
    caplog.set_level(logging.WARNING, logger="multires_q")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        provenance.check_run_dir(schema.Config(), tmp_path)
    line = the_one_warning(caplog, tmp_path / "run_config.json")
    assert "JSONDecodeError" in line and line.endswith(f"treating {tmp_path} as a fresh run")
