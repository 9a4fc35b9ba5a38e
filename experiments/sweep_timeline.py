"""The timeline of a stamped sweep log (experiments/stamp.py, experiments/gpu_sweep_runs.sh), and whether sweeps
trained the same runs.

    python experiments/sweep_timeline.py LOG [LOG ...] > timeline.json

For each log, in seconds since its process started: when the chunk began (its "chunk i/n" line: imports, the trainer
and the probe set done), when the sweep wrote its folder (the "sweep folder ... (N runs, S s)" line) with the sweep's
own count S, the last stamped line, and the process's wall time (the "wall ... s" line of /usr/bin/time). With the
results.csv beside the log (LOG with .csv for .log): the chunk's wall time (``chunk_wall_s``: the chunk's training with
what was left of its compile), for a sweep of one chunk the time after it (``after_chunk_s``: the folder line less the
chunk's start and its time), a digest of every run's results less the timing columns, so sweeps that trained the
same runs show the same digest, and (where the table has ``budget_env_steps``) the runs' env steps in their budgets
over the chunks' wall time (what was left of the compile included), the training rate at the sweep's size. With the
sweep's ``timeline/`` beside the log (LOG with _timeline for .log): its compiled chunks with and without State-Net
updates and each chunk of runs' first (``chunks``). A field the log does not show is left out.
"""

import csv
import hashlib
import json
import os
import re
import sys

from train_timeline import stamped  # the script beside this one

TIMING = ("chunk_wall_s", "wall_s_per_run")


def timeline(lines) -> dict:
    d = {}
    for t, rest in stamped(lines, d):
        if re.match(r"chunk \d+/\d+: training runs", rest):
            d.setdefault("chunk_started_s", t)
        f = re.search(r"sweep folder: .*\((\d+) runs, ([\d.]+) s\)", rest)
        if f:
            d.update(folder_written_s=t, runs=int(f[1]), sweep_count_s=float(f[2]))
    if "wall_s" in d and "last_line_s" in d:
        d["exit_s"] = round(d["wall_s"] - d["last_line_s"], 3)
    return d


def results(path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    h = hashlib.sha256()
    for row in rows:
        h.update(repr(sorted((k, v) for k, v in row.items() if k not in TIMING)).encode())
    out = {"chunk_wall_s": sorted({float(r["chunk_wall_s"]) for r in rows}), "results_sha256": h.hexdigest()[:16],
           "mean_success_rate": round(sum(float(r["success_rate"]) for r in rows) / len(rows), 4)}
    if rows and rows[0].get("budget_env_steps"):  # the runs' env steps in their budgets over the chunks' wall
        walls = {r["chunk"]: float(r["chunk_wall_s"]) for r in rows}
        out["budget_env_steps"] = sum(int(r["budget_env_steps"]) for r in rows)
        out["budget_env_steps_per_s"] = round(out["budget_env_steps"] / sum(walls.values()), 1)
    return out


def chunks(folder) -> dict:
    """The compiled chunks of a sweep's ``timeline/`` folder (copied beside the log as LOG with _timeline for .log):
    how many, how many held a State-Net update, the seconds of each kind, the median of those without one, the
    run-updates of each chunk that held any, and each chunk of runs' first compiled chunk (``first_chunk_s``: its
    executable compiled or loaded from the cache, and run the first time)."""
    times, first = [], []
    for name in sorted(os.listdir(folder)):
        with open(os.path.join(folder, name)) as f:
            these = json.load(f)["chunks"]
        times += these
        first += [these[0][0]] if these else []
    with_update = [(t, n) for t, n in times if n]
    without = sorted(t for t, n in times if not n)
    return {"chunks": len(times), "chunks_with_update": len(with_update),
            "seconds_with_update": round(sum(t for t, _ in with_update), 3),
            "seconds_without_update": round(sum(without), 3),
            "chunk_without_update_median_s": without[len(without) // 2] if without else None,
            "run_updates": sum(n for _, n in with_update), "updates_per_chunk_with_update": [n for _, n in with_update],
            "first_chunk_s": first}


def main(paths) -> dict:
    out = {}
    for path in paths:
        with open(path, errors="replace") as f:
            d = timeline(f)
        table = path[:-4] + ".csv" if path.endswith(".log") else None
        if table and os.path.isfile(table):
            d.update(results(table))
        folder = path[:-4] + "_timeline" if path.endswith(".log") else None
        if folder and os.path.isdir(folder):
            d["timeline"] = chunks(folder)
        if "folder_written_s" in d and "chunk_started_s" in d and len(d.get("chunk_wall_s", [])) == 1:  # one chunk
            d["after_chunk_s"] = round(d["folder_written_s"] - d["chunk_started_s"] - d["chunk_wall_s"][0], 3)
        out[path] = d
    return out


if __name__ == "__main__":
    json.dump(main(sys.argv[1:]), sys.stdout, indent=1)
    print()
