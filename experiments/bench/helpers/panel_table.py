"""One cold c_l table in a fresh process: `python -m bench.helpers.panel_table POINTS OUT KIND`.

KIND is fit or direct. Started by `bench.speed.panel` with cwd experiments/ and PYTHONPATH at
the code being timed, so it imports only the standard library, NumPy and that code's
multires_q (the `bench` packages it sits in import nothing). It times itself from its own first
line (the parent's clock against the child's start is unreliable; the parent times
the whole process, interpreter start-up included) and prints one JSON line.
"""

import time

T0 = time.perf_counter()

import json  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

try:
    from multires_q.aero import panel
except ImportError:  # a checkout from before the subpackages (--before)
    from multires_q import panel


def main(points: str, out: str, kind: str) -> dict:
    """Solve the table at `points`, save it to `out`; the timings and resources as a dict."""
    t1 = time.perf_counter()
    pts = np.load(points)
    t2 = time.perf_counter()
    if hasattr(panel, "lift_table_report"):
        cl, report = panel.lift_table_report(pts, fit=kind == "fit")
    else:  # code from before the lattice fit (--before)
        cl, report = panel.lift_table(pts), None
    t3 = time.perf_counter()
    np.save(out, cl)
    use = {who: resource.getrusage(getattr(resource, "RUSAGE_" + who))
           for who in ("SELF", "CHILDREN")}
    return {"import_s": t1 - T0, "table_s": t3 - t2,
            "fit": report._asdict() if report is not None else None,
            "cpu_s": sum(u.ru_utime + u.ru_stime for u in use.values()),
            "peak_rss_gib_self": use["SELF"].ru_maxrss / 1024 ** 2,  # Linux: KiB
            "peak_rss_gib_largest_worker": use["CHILDREN"].ru_maxrss / 1024 ** 2}


if __name__ == "__main__":
    print(json.dumps(main(*sys.argv[1:4])))
