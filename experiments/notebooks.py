"""Execute the notebooks in place, check them, register the kernel (`make notebooks`, `make lab`).

    python experiments/notebooks.py run [NOTEBOOK ...]     # execute in place (default: all)
    python experiments/notebooks.py check [NOTEBOOK ...]   # freshness check, executes nothing
    python experiments/notebooks.py kernel                 # register this venv's kernel
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from multires_q import notebooks  # noqa: E402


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
        print(f"kernel {notebooks.KERNEL_NAME!r} installed in {notebooks.install_kernel()}")
        return 0
    paths = args.paths or notebooks.notebook_paths()
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        parser.error(f"paths {missing} are not files")
    if args.command == "run":
        for path in paths:
            start = time.perf_counter()
            notebooks.execute(path, small=args.small)
            print(f"executed {path} in {time.perf_counter() - start:.1f} s "
                  f"({path.stat().st_size / 1024:.0f} KiB)", flush=True)
        return 0
    bad = 0
    for path in paths:
        problems = notebooks.freshness_problems(path)
        bad += bool(problems)
        print(f"{path}: " + ("fresh" if not problems else "STALE\n  " + "\n  ".join(problems)))
    if bad:
        print("rerun `make notebooks` (or: python experiments/notebooks.py run NOTEBOOK)")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
