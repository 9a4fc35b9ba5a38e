"""The sweep's report: ``results.csv``, ``summary.md`` and ``heatmap.png`` from the per-run files."""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from rsprior_jax.rundir import atomic_write, csv_text

# chunk: the first run of the chunk a run was trained in; chunk_wall_s: that chunk's wall time
# (compile included); wall_s_per_run: chunk_wall_s over the chunk's real (unpadded) runs.
RESULT_COLUMNS = ("point", "seed", "success_rate", "crash_ratio", "mean_return", "return_auc", "episodes",
                  "diverged", "chunk", "chunk_runs", "chunk_wall_s", "wall_s_per_run")
WINDOW = 100  # final success / crash / return: over each run's last WINDOW training episodes


def write_report(sweep, out: str, heatmap_axes: tuple[str, str] | None = None) -> list[dict]:
    """results.csv, summary.md and heatmap.png from the per-run files."""
    names = list(sweep.grid)
    rows = []
    for r in range(sweep.num_runs):
        with open(os.path.join(out, "runs", f"run_{r:05d}.json")) as f:
            res = json.load(f)
        rows.append({**{n: res["hypers"][n] for n in names}, **{c: res[c] for c in RESULT_COLUMNS}})
    columns = (*names, *RESULT_COLUMNS)
    atomic_write(os.path.join(out, "results.csv"), csv_text(columns, [[row[c] for c in columns] for row in rows]))

    points = sweep.points
    stats = []
    for p, point in enumerate(points):
        mine = [row for row in rows if row["point"] == p]
        agg = {k: (float(np.mean([m[k] for m in mine])), float(np.std([m[k] for m in mine])))
               for k in ("success_rate", "crash_ratio", "mean_return", "return_auc")}
        stats.append({"point": point, "agg": agg, "diverged": sum(m["diverged"] for m in mine)})
    finite = lambda x, bad: x if x == x else bad  # a point without episodes (NaN) ranks last
    ranked = sorted(stats, key=lambda s: (s["diverged"] > 0, -finite(s["agg"]["success_rate"][0], -1.0),
                                          finite(s["agg"]["crash_ratio"][0], 2.0),
                                          -finite(s["agg"]["return_auc"][0], -1e30)))
    fmt = lambda ms: f"{ms[0]:.3f} +- {ms[1]:.3f}"
    lines = [f"# Sweep on {sweep.config.env}: {len(points)} grid points x {sweep.seeds} seeds", "",
             f"Ranked by mean success rate over each run's last {WINDOW} training episodes (ties: lower crash ratio, "
             "higher return AUC; points with a diverged run last); +- is the std over seeds. Return AUC is the mean "
             "episode return over all of a run's training episodes.", "",
             "| rank | " + " | ".join(names) + " | success | crash | return (last) | return AUC | diverged |",
             "| ---: | " + " | ".join("---:" for _ in names) + " | ---: | ---: | ---: | ---: | ---: |"]
    for rank, st in enumerate(ranked, 1):
        lines.append(f"| {rank} | " + " | ".join(f"{st['point'][n]:g}" for n in names) + " | " +
                     " | ".join(fmt(st["agg"][k]) for k in ("success_rate", "crash_ratio", "mean_return", "return_auc"))
                     + f" | {st['diverged']} |")
    best = ranked[0]["point"]
    lines += ["", "Best weights: " + ", ".join(f"{n}={best[n]:g}" for n in names) +
              f" (success {fmt(ranked[0]['agg']['success_rate'])}).",
              "", f"Wall time: {sum({row['chunk']: row['chunk_wall_s'] for row in rows}.values()):.1f} s of "
              "chunk time on "
              f"{jax.device_count()} x {jax.devices()[0].device_kind}."]
    atomic_write(os.path.join(out, "summary.md"), "\n".join(lines) + "\n")
    _heatmap(sweep, stats, os.path.join(out, "heatmap.png"), heatmap_axes)
    return rows


def _heatmap(sweep, stats, png, axes=None):
    """Mean success over two grid axes (others averaged); one axis gives a bar chart."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    varying = [n for n in sweep.grid if len(sweep.grid[n]) > 1]
    axes = tuple(axes) if axes else tuple(varying[:2])
    for a in axes:
        if a not in sweep.grid:
            raise ValueError(f"heat-map axis {a!r} is not a grid name; use two of {', '.join(sweep.grid)}.")
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    if len(axes) == 2:
        xs, ys = sweep.grid[axes[0]], sweep.grid[axes[1]]
        z = np.zeros((len(ys), len(xs)))
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                z[i, j] = np.mean([st["agg"]["success_rate"][0] for st in stats
                                   if st["point"][axes[0]] == xv and st["point"][axes[1]] == yv])
        im = ax.imshow(z, origin="lower", cmap="viridis", vmin=0, vmax=1, aspect="auto")
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(axes[0])
        ax.set_ylabel(axes[1])
        for i in range(len(ys)):
            for j in range(len(xs)):
                ax.text(j, i, f"{z[i, j]:.2f}", ha="center", va="center", color="w" if z[i, j] < 0.6 else "k")
        fig.colorbar(im, label=f"success rate (last {WINDOW} episodes)")
    else:
        name = axes[0] if axes else next(iter(sweep.grid))
        vals = sweep.grid[name]
        means = [np.mean([st["agg"]["success_rate"][0] for st in stats if st["point"][name] == v]) for v in vals]
        ax.bar([f"{v:g}" for v in vals], means)
        ax.set_xlabel(name)
        ax.set_ylabel(f"success rate (last {WINDOW} episodes)")
        ax.set_ylim(0, 1)
    ax.set_title(f"{sweep.config.env}: mean success over seeds")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
