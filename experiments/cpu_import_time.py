"""A process's imports before it trains: two copies of the package side by side, in fresh processes, alternately.

Each process imports what ``python -m rsprior_jax train`` and ``python -m rsprior_jax sweep`` import before their
first trace (``drivers.runner``, ``sweep``) and builds the default env1 (``envs.make``), with ``-X importtime``;
the wall of the whole process and the import tree's total are kept, with the heavy modules it loaded.

    python experiments/cpu_import_time.py --before build/imp_before --after . --pairs 10 --out results/cpu_import_time

The copies are package roots (a folder holding ``rsprior_jax/`` and ``assets/``, e.g. from ``git archive``); each
process runs in a scratch folder with that root alone on ``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

PROGRAM = """
import json, sys, time
t0 = time.perf_counter()
import rsprior_jax.drivers.runner, rsprior_jax.sweep
t1 = time.perf_counter()
from rsprior_jax import envs
envs.make("env1")
t2 = time.perf_counter()
heavy = ("mujoco.mjx", "trimesh", "networkx", "scipy")
print(json.dumps({"import_s": t1 - t0, "env_s": t2 - t1, "loaded": {m: m in sys.modules for m in heavy},
                  "module_file": rsprior_jax.__file__}))
"""


def one(root: str, scratch: str) -> dict:
    env = {**os.environ, "PYTHONPATH": os.path.abspath(root), "JAX_PLATFORMS": "cpu"}
    t = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", PROGRAM], cwd=scratch, env=env, capture_output=True, text=True
    )
    wall = time.perf_counter() - t
    if out.returncode:
        raise SystemExit(f"{root}: exit {out.returncode}\n{out.stderr[-2000:]}")
    row = json.loads(out.stdout.strip().splitlines()[-1])
    tree = [ln for ln in out.stderr.splitlines() if ln.startswith("import time:") and "|" in ln]
    total_us = sum(int(ln.split("|")[0].split(":")[1]) for ln in tree[1:])  # self times; the header line first
    return {**row, "wall_s": wall, "import_tree_self_s": total_us / 1e6}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--before", required=True)
    p.add_argument("--after", required=True)
    p.add_argument("--pairs", type=int, default=10)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    for root in (a.before, a.after):
        if not os.path.isdir(os.path.join(root, "rsprior_jax")):
            p.error(f"{root!r} holds no rsprior_jax/ package")
    if a.pairs < 1:
        p.error("--pairs must be at least 1")
    os.makedirs(a.out, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        one(a.before, scratch), one(a.after, scratch)  # uncounted: the files into the page cache
        for i in range(a.pairs):
            order = ("before", "after") if i % 2 == 0 else ("after", "before")
            for which in order:
                rows.append({"pair": i, "package": which, **one(getattr(a, which), scratch)})
                print(json.dumps(rows[-1]), flush=True)
    summary = {
        which: {
            k: statistics.median(r[k] for r in rows if r["package"] == which)
            for k in ("wall_s", "import_s", "env_s", "import_tree_self_s")
        }
        for which in ("before", "after")
    }
    pairs = [
        {k: next(r for r in rows if r["pair"] == i and r["package"] == "before")[k]
         - next(r for r in rows if r["pair"] == i and r["package"] == "after")[k] for k in ("wall_s", "import_s")}
        for i in range(a.pairs)
    ]
    summary["pairs_before_minus_after"] = pairs
    summary["pairs_after_faster_wall"] = sum(d["wall_s"] > 0 for d in pairs)
    with open(os.path.join(a.out, "import_time.json"), "w") as f:
        json.dump({"roots": {"before": a.before, "after": a.after}, "rows": rows, "summary": summary}, f, indent=1)
    print(json.dumps({k: v for k, v in summary.items() if k != "pairs_before_minus_after"}, indent=1))


if __name__ == "__main__":
    main()
