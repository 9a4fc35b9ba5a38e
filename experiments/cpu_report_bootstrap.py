"""A finished sweep's report (``sweep_report.write_report``: results.csv, points.csv, summary.md, the heat map)
written again, with each bootstrap's distinct resamples computed once (the package, ``stats._once_per_resample``)
and with every resample computed (the package before), alternating, in one process.

    python experiments/cpu_report_bootstrap.py SWEEP_DIR --grid '...' [--preset tiny] [--seeds 3] --out FILE

SWEEP_DIR is a finished sweep of that grid, preset and seed count (its run files are read, its report rewritten).
Each write starts from an empty interval memo (``stats._CI_MEMO``), as a fresh process would; the files written by the
two forms are compared byte for byte (the heat map's PNG aside, whose metadata may hold a date).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from rsprior_jax import options as O  # noqa: E402
from rsprior_jax import stats  # noqa: E402
from rsprior_jax.drivers.measure import versions  # noqa: E402
from rsprior_jax.drivers.sweep import Sweep  # noqa: E402
from rsprior_jax.drivers.sweep_grid import parse_grid  # noqa: E402
from rsprior_jax.drivers.sweep_report import write_report  # noqa: E402

ONCE = stats._once_per_resample
FORMS = {"once_per_resample": ONCE, "every_resample": lambda func: func}
TEXT = ("results.csv", "points.csv", "summary.md")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder")
    p.add_argument("--grid", required=True)
    p.add_argument("--preset", default="tiny")
    p.add_argument("--env", default="env1")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    cfg, hypers = O.build(args.preset, env=args.env, set={}, env_set=[], hyper=[])
    sweep = Sweep(cfg, {k: float(v) for k, v in hypers.items()}, parse_grid(args.grid), args.seeds, 0, None)
    times = {n: [] for n in FORMS}
    files = {}
    for i in range(args.repeats + 1):  # the first round warms up (imports, matplotlib's fonts)
        for name, form in FORMS.items():
            stats._once_per_resample = form
            stats._CI_MEMO.clear()
            t = time.perf_counter()
            write_report(sweep, args.folder)
            if i:
                times[name].append(time.perf_counter() - t)
            files[name] = {f: open(os.path.join(args.folder, f)).read() for f in TEXT}
    stats._once_per_resample = ONCE
    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "cpus": os.cpu_count(), "versions": versions(),
           "folder": args.folder, "grid": args.grid, "preset": args.preset, "seeds": args.seeds,
           "runs": sweep.num_runs, "times_s": times, "median_s": {n: statistics.median(t) for n, t in times.items()},
           "same_files": all(files["once_per_resample"][f] == files["every_resample"][f] for f in TEXT)}
    out["speedup"] = out["median_s"]["every_resample"] / out["median_s"]["once_per_resample"]
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps({k: out[k] for k in ("median_s", "speedup", "same_files")}))


if __name__ == "__main__":
    main()
