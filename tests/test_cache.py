"""Lift-table cache: hit, miss, mismatch and corruption."""

import logging
import os
import stat

import numpy as np
import pytest
from conftest import the_one_warning

from multires_q.aero import cache, solver
from multires_q.core.errors import ConfigError

POINTS = np.array([[12.0, 2.0, 0.4, 0.0], [10.0, 0.0, 0.4, 2.0], [18.0, 5.0, 0.2, -3.0]])
SETTINGS = {"n_panels": 32}  # coarse: these tests are about the cache, not the numbers


def test_second_call_is_a_hit_with_identical_numbers(tmp_path):
    first = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    second = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    assert not first.hit and second.hit and first.path == second.path
    np.testing.assert_array_equal(first.cl, second.cl)
    # The numbers are the solver's, point by point in order: one direct solve per airfoil at its
    # own angle (no chunks, workers or cos/sin decomposition as in lift_table).
    direct = [float(solver.solve_airfoil(*p, n_panels=32).cl) for p in POINTS]
    np.testing.assert_allclose(second.cl, direct, rtol=1e-12, atol=1e-12)
    plain = cache.cached_lift_table(POINTS, cache_dir=tmp_path, **SETTINGS)
    assert isinstance(plain, np.ndarray)
    np.testing.assert_array_equal(plain, second.cl)
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp")]  # atomic write cleaned up


def test_anything_that_changes_the_answer_changes_the_key():
    base = cache.cache_key(POINTS, **SETTINGS)
    assert cache.cache_key(POINTS, n_panels=34) != base
    assert cache.cache_key(POINTS, n_panels=32, closed_te=False) != base
    assert cache.cache_key(POINTS, n_panels=(32, 64)) != base
    moved = POINTS.copy()
    moved[0, 0] += 1e-12
    assert cache.cache_key(moved, **SETTINGS) != base
    assert cache.cache_key(POINTS, n_panels=32, chunk=7, workers=1) == base  # layout only


def test_the_cache_folder_it_creates_is_private_to_its_user(tmp_path):
    folder = tmp_path / "shared" / "panel"
    cache.cached_lift_table_info(POINTS, cache_dir=folder, **SETTINGS)
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert stat.S_IMODE(folder.parent.stat().st_mode) == 0o700


def test_corrupt_file_is_reported_in_one_log_line_and_recomputed(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="multires_q")
    first = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    with open(first.path, "wb") as f:
        f.write(b"not an npz")
    again = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    line = the_one_warning(caplog, first.path)
    assert "unreadable" in line and line.endswith("; recomputing") and "\n" not in line
    assert not again.hit
    np.testing.assert_array_equal(again.cl, first.cl)
    assert cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS).hit


@pytest.mark.parametrize("tamper", ["key", "shape", "nan"])
def test_mismatched_or_non_finite_file_is_never_used(tmp_path, tamper, caplog):
    first = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    with np.load(first.path) as data:
        fields = {k: data[k] for k in data.files}
    if tamper == "key":
        fields["key"] = np.array("0" * 64)
        fields["cl"] = fields["cl"] + 1.0
    elif tamper == "shape":
        fields["cl"] = fields["cl"][:2]
    else:
        fields["cl"] = np.full(3, np.nan)
    np.savez(first.path, **fields)
    caplog.set_level(logging.WARNING, logger="multires_q")
    again = cache.cached_lift_table_info(POINTS, cache_dir=tmp_path, **SETTINGS)
    assert the_one_warning(caplog, first.path).endswith("; recomputing")
    assert not again.hit
    np.testing.assert_array_equal(again.cl, first.cl)


def test_bad_cache_settings_raise_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cache_dir"):
        cache.cached_lift_table(POINTS, cache_dir=None)
    with pytest.raises(ConfigError, match="setting"):
        cache.cached_lift_table(POINTS, cache_dir=tmp_path, n_panel=32)
