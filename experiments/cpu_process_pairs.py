"""A command's process wall from two copies of the package, side by side: one uncounted process of each first (each
copy keeps its own traced programs, `rsprior_jax/exports.py`, on the shared compile cache), then PAIRS pairs in the
order A B, B A, A B, ... Each process is timed from its start to its end, and to its last line of output, so the time
after the last line (the process's end) shows apart.

    python experiments/cpu_process_pairs.py --a /tmp/before --b . --pairs 8 --json out.json -- \\
        -m rsprior_jax.sweep --env env1 --preset tiny --seeds 2 --episodes 6 --out /tmp/sw --overwrite --grid w_reg=1,3

--a and --b are folders holding a copy of the package (``rsprior_jax/``, and ``assets/`` beside it); each process
runs in its folder with it first on ``sys.path``, as ``python -m`` from there would. The compile cache is
$RSPRIOR_JAX_CACHE for all of them. --env-a / --env-b: environment assignments for one copy's processes (the same
folder twice compares two settings of one package).
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time


def one(folder, cmd, extra=()):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.path.abspath(folder), os.environ.get("PYTHONPATH", "")]))
    env.update(pair.split("=", 1) for pair in extra)
    t0 = time.perf_counter()
    child = subprocess.Popen([sys.executable, *cmd], cwd=folder, env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT)
    last, tail = t0, b""
    for line in child.stdout:
        if line.strip():
            last, tail = time.perf_counter(), line
    code = child.wait()
    end = time.perf_counter()
    return {"wall_s": round(end - t0, 4), "last_line_s": round(last - t0, 4), "after_last_line_s": round(end - last, 4),
            "exit_code": code, "last_line": tail.decode(errors="replace").strip()}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--a", required=True, help="folder of copy A (before)")
    p.add_argument("--b", required=True, help="folder of copy B (after)")
    p.add_argument("--env-a", nargs="*", default=[], metavar="NAME=VALUE", help="environment of copy A's processes")
    p.add_argument("--env-b", nargs="*", default=[], metavar="NAME=VALUE", help="environment of copy B's processes")
    p.add_argument("--pairs", type=int, default=8)
    p.add_argument("--json", required=True)
    p.add_argument("cmd", nargs=argparse.REMAINDER, help="-- then python's arguments, e.g. -m rsprior_jax.sweep ...")
    a = p.parse_args()
    cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
    folders, envs = {"a": a.a, "b": a.b}, {"a": a.env_a, "b": a.env_b}
    rows = [dict(one(folders[k], cmd, envs[k]), copy=k, counted=False) for k in "ab"]
    if any(r["exit_code"] for r in rows):
        sys.exit(f"an uncounted process failed: {rows}")
    for i in range(a.pairs):
        for k in ("ab" if i % 2 == 0 else "ba"):
            rows.append(dict(one(folders[k], cmd, envs[k]), copy=k, counted=True, pair=i))
            print(json.dumps(rows[-1]), flush=True)
    bad = [r for r in rows if r["exit_code"] != 0]
    if bad:
        sys.exit(f"a process failed: {bad[0]}")
    summary = {}
    for k in "ab":
        mine = [r for r in rows if r["counted"] and r["copy"] == k]
        summary[k] = {f: statistics.median(r[f] for r in mine) for f in ("wall_s", "last_line_s", "after_last_line_s")}
    b_less = [next(r for r in rows if r.get("pair") == i and r["copy"] == "a")["wall_s"]
              - next(r for r in rows if r.get("pair") == i and r["copy"] == "b")["wall_s"] for i in range(a.pairs)]
    summary["wall_a_less_b_per_pair_s"] = [round(x, 4) for x in b_less]
    summary["pairs_b_shorter"] = sum(x > 0 for x in b_less)
    out = {"a": os.path.abspath(a.a), "b": os.path.abspath(a.b), "env_a": a.env_a, "env_b": a.env_b, "cmd": cmd,
           "summary": summary, "rows": rows}
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
