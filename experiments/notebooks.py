"""Execute the notebooks in place, check them, register the kernel (`make notebooks`, `make lab`).

    python experiments/notebooks.py run [NOTEBOOK ...]     # execute in place (default: all)
    python experiments/notebooks.py check [NOTEBOOK ...]   # freshness check, executes nothing
    python experiments/notebooks.py kernel                 # register this venv's kernel

The notebooks are committed with their outputs. `execute` (what `make notebooks` runs) executes
one top to bottom in a fresh kernel and stamps every code cell with the SHA-256 of its source
(`cell.metadata["multires_q"]["source_sha256"]`) and the notebook with the size it ran at.
`freshness_problems` reads a stored notebook without executing anything: a code cell whose
source no longer matches its stamp (edited, not re-executed), execution counts other than
1..n in order (cells run out of order, or added and never run), an error output, or a notebook
that was not executed by `execute` at the documented size is reported. Pixel outputs are not
compared: a change in the library that moves a figure is caught by rerunning the notebooks
(`tests/test_notebooks.py` executes them at the small size), not by this check.

nbformat and nbclient come with the `notebooks` extra; they are imported by the functions
that need them. A tool beside the library, not part of it: `tests/test_notebooks.py` imports
it as `notebooks` (pytest's pythonpath holds experiments/).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import time
from pathlib import Path

KERNEL_NAME = "multires_q"  # the project's kernel (`install_kernel`); the notebooks name it
KERNEL_DISPLAY_NAME = "Python 3 (multires_q)"
SMALL_ENV = "MULTIRES_Q_NOTEBOOK_SMALL"  # "1": the notebooks' small (test) size
STAMP_KEY = "multires_q"  # the metadata key of the stamps
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
# The committed notebooks; a new one is added here, to the README's "Explore in Jupyter" table,
# and executed once with `make notebooks` (tests/test_notebooks.py checks all three agree).
DOCUMENTED = ("01_panel_solver.ipynb", "02_multiresolution_walkthrough.ipynb",
              "03_sweep_results.ipynb", "04_your_own_algorithm.ipynb")


def notebook_dir() -> Path:
    """The repository's notebooks/ directory."""
    return Path(__file__).resolve().parents[1] / "notebooks"


def notebook_paths(directory: Path | None = None) -> list[Path]:
    """Every notebook in `directory` (default notebooks/), in name order."""
    return sorted((directory or notebook_dir()).glob("*.ipynb"))


def source_digest(source: str) -> str:
    """SHA-256 of a cell's source, as stamped into its metadata."""
    return hashlib.sha256(source.encode("utf-8")).hexdigest()


def execute(path: Path, *, small: bool = False, kernel_name: str = "python3",
            timeout: int = 1800, cwd: Path | None = None) -> None:
    """Execute the notebook at `path` in place and stamp it (module docstring).

    The kernel runs in `cwd` (default: the notebook's directory; the notebooks expect
    notebooks/, so a copy elsewhere is run with `cwd=notebook_dir()`).
    The kernel inherits this process's environment with `MULTIRES_Q_NOTEBOOK_SMALL` set from
    `small` and PYTHONHASHSEED=0; `kernel_name="python3"` runs this interpreter. Outputs are
    kept without execution timings, and widget views (whose model ids are random) and widget
    state are dropped, leaving the widget's text, so a rerun of unchanged code and data
    rewrites the same file.
    """
    import nbformat

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
            cell.metadata.pop("execution", None)
            cell.metadata.pop(STAMP_KEY, None)
    env = {**os.environ, SMALL_ENV: "1" if small else "0", "PYTHONHASHSEED": "0"}
    client = _client_class()(
        nb, timeout=timeout, kernel_name=kernel_name, allow_errors=False,
        record_timing=False,  # (store_widget_state=False breaks nbclient 0.11 on an Output
        # widget: the state is stored, then dropped below)
        resources={"metadata": {"path": str(cwd or path.parent)}})
    client.execute(env=env)  # passed on to the kernel manager's start_kernel
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        cell.metadata[STAMP_KEY] = {"source_sha256": source_digest(cell.source)}
        for out in cell.outputs:
            if WIDGET_VIEW in out.get("data", {}):
                del out["data"][WIDGET_VIEW]
    nb.metadata.pop("widgets", None)
    nb.metadata["kernelspec"] = {"name": KERNEL_NAME, "display_name": KERNEL_DISPLAY_NAME,
                                 "language": "python"}
    nb.metadata[STAMP_KEY] = {"executed_by": "make notebooks", "small": small}
    nbformat.validate(nb)
    nbformat.write(nb, path)


POLL_SLICE_S = 1.0  # the longest a missed wake-up of the client's poll can cost


def _poll_in_slices(channel, slice_s: float = POLL_SLICE_S) -> None:
    """Make an async kernel-client channel's `get_msg(timeout)` poll in `slice_s` slices.

    nbclient waits for a cell's reply with one `await socket.poll(timeout)` of the whole cell
    timeout. Under load, the asyncio poll of pyzmq 27 can miss the socket's (edge-triggered)
    wake-up: the reply is there, but the poll sleeps on until its timer fires, then finds the
    message and goes on without an error. Measured: the panel notebook, 14 s alone, waited 614 s
    (its 600 s timeout) on a finished cell while the rest of the suite ran. Polling in slices
    bounds that wait by one slice; the overall timeout is unchanged.
    """
    import queue

    get = channel.get_msg

    async def get_msg(timeout: float | None = None):
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = slice_s if deadline is None else max(0.0, min(slice_s,
                                                                 deadline - time.monotonic()))
            try:
                return await get(timeout=left)
            except queue.Empty:
                if deadline is not None and time.monotonic() >= deadline:
                    raise

    channel.get_msg = get_msg


def _client_class():
    from nbclient import NotebookClient

    class SlicedPollClient(NotebookClient):
        """nbclient's client, its shell and IOPub waits polled in slices (`_poll_in_slices`)."""

        async def async_start_new_kernel_client(self):
            kc = await super().async_start_new_kernel_client()
            _poll_in_slices(kc.shell_channel)
            _poll_in_slices(kc.iopub_channel)
            return kc

    return SlicedPollClient


def freshness_problems(path: Path) -> list[str]:
    """Why the stored notebook at `path` is not what `execute` would leave; [] if fresh."""
    import nbformat

    path = Path(path)
    nb = nbformat.read(path, as_version=4)
    problems = []
    try:
        nbformat.validate(nb)
    except nbformat.ValidationError as err:
        problems.append(f"invalid notebook: {err.message}")
    stamp = nb.metadata.get(STAMP_KEY, {})
    if stamp.get("small", True) is not False:
        problems.append("not executed by `make notebooks` at the documented size "
                        f"(metadata {STAMP_KEY!r} = {stamp!r})")
    code = [c for c in nb.cells if c.cell_type == "code"]
    for i, cell in enumerate(code, start=1):
        where = f"code cell {i}"
        recorded = cell.metadata.get(STAMP_KEY, {}).get("source_sha256")
        if recorded != source_digest(cell.source):
            problems.append(f"{where}: source changed since it was executed"
                            if recorded else f"{where}: never executed by `make notebooks`")
        if cell.execution_count != i:
            problems.append(f"{where}: execution count {cell.execution_count}, expected {i}")
        for out in cell.outputs:
            if out.output_type == "error":
                problems.append(f"{where}: error output {out.get('ename')}: {out.get('evalue')}")
            elif (out.output_type == "stream" and out.get("name") == "stderr"
                  and "Traceback" in out.get("text", "")):
                problems.append(f"{where}: a traceback on stderr")
    return problems


def install_kernel(prefix: str | None = None) -> str:
    """Register this interpreter as the project's Jupyter kernel under `prefix` (default:
    sys.prefix, i.e. the virtual environment). Returns the kernelspec's directory."""
    import sys

    from ipykernel.kernelspec import install

    return install(kernel_name=KERNEL_NAME, display_name=KERNEL_DISPLAY_NAME,
                   prefix=prefix or sys.prefix)


def main(argv=None) -> int:
    """Parse arguments and run one subcommand."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("run", "check"):
        p = sub.add_parser(name)
        p.add_argument("paths", nargs="*", type=Path, help="default: every notebooks/*.ipynb")
    sub.choices["run"].add_argument("--small", action="store_true",
                                    help="the tests' small size (not for committing)")
    sub.add_parser("kernel")
    args = parser.parse_args(argv)
    if args.command == "kernel":
        print(f"kernel {KERNEL_NAME!r} installed in {install_kernel()}")
        return 0
    paths = args.paths or notebook_paths()
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        parser.error(f"paths {missing} are not files")
    if args.command == "run":
        for path in paths:
            start = time.perf_counter()
            execute(path, small=args.small)
            print(f"executed {path} in {time.perf_counter() - start:.1f} s "
                  f"({path.stat().st_size / 1024:.0f} KiB)", flush=True)
        return 0
    bad = 0
    for path in paths:
        problems = freshness_problems(path)
        bad += bool(problems)
        print(f"{path}: " + ("fresh" if not problems else "STALE\n  " + "\n  ".join(problems)))
    if bad:
        print("rerun `make notebooks` (or: python experiments/py run NOTEBOOK)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
