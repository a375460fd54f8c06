"""The committed notebooks are fresh (`make notebooks` made them from this code) and still run.

The notebooks are committed with their outputs. The freshness tests read them without executing
anything (`notebooks.freshness_problems`): every code cell's source matches the hash
stamped when `make notebooks` executed it, execution counts are 1..n, no cell holds an error,
and each shows a figure. The slow tests execute a copy of each at its small size
(`MULTIRES_Q_NOTEBOOK_SMALL=1`, read in its first, "parameters" cell), with the kernel in
notebooks/ as Jupyter runs it, so a library change that breaks a notebook is caught too.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from pathlib import Path

import nbformat
import pytest

import notebooks

ROOT = Path(__file__).resolve().parents[1]
PATHS = notebooks.notebook_paths()
MAX_KIB = 400  # per notebook, outputs included: figures at 72 dpi keep them far below


def test_the_notebooks_are_the_documented_ones():
    # A new notebook is added to notebooks.DOCUMENTED and to the README's table, and executed.
    assert [p.name for p in PATHS] == list(notebooks.DOCUMENTED)
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Explore in Jupyter", 1)[1].split("\n## ", 1)[0]
    assert [n for n in notebooks.DOCUMENTED if f"`{n}`" not in section] == []


# 04 shows how to plug your own algorithm into the environment, which takes a `def`.
USER_CODE = {"04_your_own_algorithm.ipynb"}


@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.stem)
def test_notebook_has_a_parameters_cell_first_and_no_logic_of_its_own(path):
    nb = nbformat.read(path, as_version=4)
    assert json.loads(path.read_text())["nbformat"] == 4  # as stored, not as converted
    code = [c for c in nb.cells if c.cell_type == "code"]
    first = code[0]
    assert "parameters" in first.metadata.get("tags", [])
    assert f'os.environ.get("{notebooks.SMALL_ENV}") == "1"' in first.source
    # No logic of their own: the notebooks call multires_q, they define nothing (except those
    # whose point is user-written code).
    if path.name not in USER_CODE:
        assert not any(line.lstrip().startswith(("def ", "class "))
                       for c in code for line in c.source.splitlines())
    assert nb.metadata.kernelspec.name == notebooks.KERNEL_NAME


@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.stem)
def test_committed_notebook_is_fresh_and_shows_its_figures(path):
    assert notebooks.freshness_problems(path) == [], "run `make notebooks`"
    nb = nbformat.read(path, as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert [o for o in outputs if "image/png" in o.get("data", {})], "a notebook with no figure"
    assert path.stat().st_size < MAX_KIB * 1024


@pytest.fixture
def fresh_copy(tmp_path) -> Path:
    """A copy of the committed panel notebook, which the check finds fresh."""
    copy = tmp_path / PATHS[0].name
    shutil.copy(PATHS[0], copy)
    assert notebooks.freshness_problems(copy) == []
    return copy


def _edit(path: Path, change) -> list[str]:
    nb = nbformat.read(path, as_version=4)
    change(nb, [c for c in nb.cells if c.cell_type == "code"])
    nbformat.write(nb, path)
    return notebooks.freshness_problems(path)


def test_a_code_cell_edited_but_not_reexecuted_is_stale(fresh_copy):
    def edit(nb, code):
        code[1].source += "\nprint('edited')"
    assert _edit(fresh_copy, edit) == ["code cell 2: source changed since it was executed"]


def test_a_cell_added_and_never_run_is_stale(fresh_copy):
    n = _n_code(PATHS[0]) + 1
    assert _edit(fresh_copy, lambda nb, code: nb.cells.append(
        nbformat.v4.new_code_cell("print(1)"))) == [
        f"code cell {n}: never executed by `make notebooks`",
        f"code cell {n}: execution count None, expected {n}"]


def _n_code(path: Path) -> int:
    return sum(c.cell_type == "code" for c in nbformat.read(path, as_version=4).cells)


def test_cells_run_out_of_order_or_rerun_in_jupyter_are_stale(fresh_copy):
    def reorder(nb, code):
        code[0].execution_count, code[1].execution_count = 2, 1
    problems = _edit(fresh_copy, reorder)
    assert problems == ["code cell 1: execution count 2, expected 1",
                        "code cell 2: execution count 1, expected 2"]


def test_an_error_output_is_stale(fresh_copy):
    def fail(nb, code):
        code[-1].outputs.append(nbformat.v4.new_output(
            "error", ename="ValueError", evalue="boom", traceback=[]))
    assert _edit(fresh_copy, fail) == [f"code cell {_n_code(PATHS[0])}: error output "
                                       "ValueError: boom"]


def test_stripped_outputs_and_the_small_size_are_not_what_make_notebooks_commits(fresh_copy):
    def strip(nb, code):
        for c in code:
            c.outputs, c.execution_count = [], None
        nb.metadata[notebooks.STAMP_KEY]["small"] = True
    problems = _edit(fresh_copy, strip)
    assert problems[0].startswith("not executed by `make notebooks` at the documented size")
    assert len(problems) == 1 + _n_code(PATHS[0])  # plus one count per cell


def test_the_check_command_exits_nonzero_on_a_stale_notebook(fresh_copy, tmp_path, capsys):
    spec = importlib.util.spec_from_file_location("notebooks_cli",
                                                  ROOT / "experiments" / "notebooks.py")
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)  # in-process: a subprocess would import JAX again (~8 s)
    assert cli.main(["check", str(fresh_copy)]) == 0
    stale = tmp_path / "stale.ipynb"
    shutil.copy(fresh_copy, stale)
    _edit(stale, lambda nb, code: setattr(code[0], "source", code[0].source + "\n# x"))
    capsys.readouterr()
    assert cli.main(["check", str(fresh_copy), str(stale)]) == 1
    out = capsys.readouterr().out
    assert f"{fresh_copy}: fresh" in out
    assert f"{stale}: STALE\n  code cell 1: source changed since it was executed" in out
    assert "make notebooks" in out


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("notebook_panel_cache")


# 02 draws a finished smoke run and 03 aggregates a smoke sweep: both read the sweep that
# tests/test_sweeps.py checks (its g_f = 0.5 job is the smoke run 02 would make, but for g_f).
READS_THE_SWEEP = {"02_multiresolution_walkthrough", "03_sweep_results"}


@pytest.mark.slow
@pytest.mark.parametrize("path", [
    pytest.param(p, marks=pytest.mark.xdist_group("sweep")) if p.stem in READS_THE_SWEEP else p
    for p in PATHS], ids=lambda p: p.stem)
def test_notebook_executes_at_the_small_size(path, cache_dir, monkeypatch, tmp_path, request):
    # The kernel inherits this environment; it runs in notebooks/, the copy is elsewhere.
    monkeypatch.setenv("MULTIRES_Q_CACHE_DIR", str(cache_dir))
    monkeypatch.setenv("MULTIRES_Q_RUN_DIR", str(tmp_path / "run"))
    monkeypatch.delenv("MULTIRES_Q_SWEEP_DIR", raising=False)
    if path.stem in READS_THE_SWEEP:  # the session's smoke sweep (conftest), not a run of its own
        sweep = request.getfixturevalue("sweep")
        monkeypatch.setenv("MULTIRES_Q_SWEEP_DIR", str(sweep.dir))
        job = next(d for d in sweep.dir.iterdir() if "discretization.g_f=0.5" in d.name)
        monkeypatch.setenv("MULTIRES_Q_RUN_DIR", str(job))
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the notebooks' temporary directories
    copy = tmp_path / path.name
    shutil.copy(path, copy)
    notebooks.execute(copy, small=True, cwd=notebooks.notebook_dir(), timeout=600)
    # Executed and stamped: only the size differs from a committed notebook.
    assert [re.sub(r" \(metadata.*", "", p) for p in notebooks.freshness_problems(copy)] == [
        "not executed by `make notebooks` at the documented size"]
    nb = nbformat.read(copy, as_version=4)
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert [o for o in outputs if "image/png" in o.get("data", {})], "a notebook with no figure"
    assert "Traceback" not in json.dumps(outputs)
