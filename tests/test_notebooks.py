"""Every notebook in notebooks/ runs top to bottom at its small size, so none can rot.

Each notebook reads its size from `MULTIRES_Q_NOTEBOOK_SMALL` in its first ("parameters") cell
and its panel-table cache from `MULTIRES_Q_CACHE_DIR`; the kernel is this interpreter's
ipykernel (jupyter_client runs the `python3` kernel with `sys.executable`), started in
notebooks/ as Jupyter would.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("notebook_panel_cache")


def test_there_are_the_three_documented_notebooks():
    assert [p.name for p in PATHS] == ["01_panel_solver.ipynb",
                                       "02_multiresolution_walkthrough.ipynb",
                                       "03_sweep_results.ipynb"]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.stem)
def test_notebook_is_stored_clean_with_a_parameters_cell_first(path):
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    assert json.loads(path.read_text())["nbformat"] == 4  # as stored, not as converted
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code), "strip outputs"
    first = code[0]
    assert "parameters" in first.metadata.get("tags", [])
    assert 'os.environ.get("MULTIRES_Q_NOTEBOOK_SMALL") == "1"' in first.source
    # No logic of their own: the notebooks call multires_q, they define nothing.
    assert not any(line.lstrip().startswith(("def ", "class "))
                   for c in code for line in c.source.splitlines())


@pytest.mark.slow
@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.stem)
def test_notebook_executes_at_the_small_size(path, cache_dir, monkeypatch, tmp_path):
    # The kernel inherits this environment.
    monkeypatch.setenv("MULTIRES_Q_NOTEBOOK_SMALL", "1")
    monkeypatch.setenv("MULTIRES_Q_CACHE_DIR", str(cache_dir))
    monkeypatch.setenv("MULTIRES_Q_RUN_DIR", str(tmp_path / "run"))
    monkeypatch.delenv("MULTIRES_Q_SWEEP_DIR", raising=False)
    monkeypatch.setenv("PYTHONHASHSEED", "0")
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the notebooks' temporary directories
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=600, kernel_name="python3", allow_errors=False,
                            resources={"metadata": {"path": str(NOTEBOOKS)}})
    client.execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "stream" and o.name == "stderr"
                and "Error" in o.text]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    assert images, "a notebook that shows no figure"
    text = json.dumps(outputs)
    assert "Traceback" not in text
