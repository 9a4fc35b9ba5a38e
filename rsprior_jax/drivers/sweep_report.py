"""The sweep's report: ``results.csv``, ``points.csv``, ``summary.md`` and ``heatmap.png`` / ``points.png``
from the per-run files."""

from __future__ import annotations

import json
import math
import os

import jax
import numpy as np

from rsprior_jax import config as C, stats, stats_text
from rsprior_jax.rundir import atomic_write, csv_text, summarize_log
from rsprior_jax.train import DIAGNOSTICS

# chunk: the first run of the chunk a run was trained in; chunk_wall_s: that chunk's wall time
# (compile included); wall_s_per_run: chunk_wall_s over the chunk's real (unpadded) runs.
# state_updates: the run's State-Net updates; budget_env_steps: its env steps up to its last budget
# episode (measure.run_budget_env_steps: not those its envs take while the chunk's other runs finish);
# then train.DIAGNOSTICS of its last one (NaN before the first). For a representation without
# State-Net updates the probe_r2_* columns hold the final probe scores (Trainer.probe_scores) instead.
# A diagnostic named like a hyperparameter (the measured mask fractions dynamics_pair_frac and causality_pair_frac,
# beside the hyperparameters that set them) gets the column NAME_measured, so that neither overwrites the other.
DIAGNOSTIC_COLUMNS = {k: f"{k}_measured" if k in C.DEFAULT_HYPERS else k for k in DIAGNOSTICS}
RESULT_COLUMNS = ("point", "point_name", "seed", "success_rate", "crash_ratio", "mean_return", "return_auc",
                  "episodes", "diverged", "chunk", "chunk_runs", "chunk_wall_s", "wall_s_per_run", "state_updates",
                  "budget_env_steps", *DIAGNOSTIC_COLUMNS.values())
_DIAGNOSTIC_OF = {column: k for k, column in DIAGNOSTIC_COLUMNS.items()}
WINDOW = 100  # final success / crash / return: over each run's last WINDOW training episodes
CURVE_WINDOW = 50  # the run files' success_curve / crash_curve: means per CURVE_WINDOW episodes
HEADING = "probe_r2_heading"


def window_curve(values, k: int, window: int = CURVE_WINDOW) -> list[float]:
    """Mean of `values`' first `k` entries per consecutive `window` (the last window may be shorter)."""
    x = np.asarray(values, float)[:k]
    return [float(x[i:i + window].mean()) for i in range(0, k, window)]


def run_results(log, episodes, window=WINDOW):
    """Per-run outcome (results.csv columns and the curves) from the episode log {field: [R, budget]} and counts [R]."""
    summary = summarize_log(log, episodes, window)
    return [{"success_rate": summary["last_success"][r], "crash_ratio": summary["last_crash"][r],
             "mean_return": summary["last_return"][r], "return_auc": summary["return_auc"][r],
             "episodes": int(episodes[r]), "curve_window": CURVE_WINDOW,
             "success_curve": window_curve(log["reached"][r], int(episodes[r])),
             "crash_curve": window_curve(log["crashed"][r], int(episodes[r]))} for r in range(len(episodes))]


def _number(value):
    """A run file's value as a float (null -> NaN)."""
    return float("nan") if value is None else float(value)


def run_row(res: dict, axes) -> dict:
    """One results.csv row {column: value} of a run file (files of older versions lack some fields: NaN)."""
    row = {n: res["hypers"][n] for n in axes}
    for c in RESULT_COLUMNS:
        if c in ("point", "seed", "episodes", "chunk", "chunk_runs", "diverged"):
            row[c] = res[c]
        elif c in ("state_updates", "budget_env_steps"):  # counts; empty where an older run file lacks them
            row[c] = res.get(c, "")
        elif c == "point_name":
            row[c] = res.get(c, str(res["point"]))
        elif c in _DIAGNOSTIC_OF:
            row[c] = _number((res.get("diagnostics") or {}).get(_DIAGNOSTIC_OF[c]))
        else:
            row[c] = _number(res.get(c))
    for k, v in (res.get("probe_scores") or {}).items():  # a representation without State-Net updates
        if k in row and math.isnan(row[k]):
            row[k] = _number(v)
    return row


def point_stats(rows: list[dict]) -> dict:
    """Aggregates over one point's runs: success / crash ``stats.summarize_seeds``, std, worst seed,
    heading probe R^2 mean, return AUC mean, diverged count."""
    col = lambda k: np.array([r[k] for r in rows], float)
    success, crash = col("success_rate"), col("crash_ratio")
    finite = lambda x: x[np.isfinite(x)]
    nanmean = lambda x: float(finite(x).mean()) if finite(x).size else float("nan")
    return {"success": stats.summarize_seeds(success), "crash": stats.summarize_seeds(crash),
            "success_std": float(np.std(finite(success))) if finite(success).size else float("nan"),
            "success_worst": float(finite(success).min()) if finite(success).size else float("nan"),
            "crash_std": float(np.std(finite(crash))) if finite(crash).size else float("nan"),
            "heading_r2_mean": nanmean(col(HEADING)), "return_auc_mean": nanmean(col("return_auc")),
            "diverged": int(sum(bool(r["diverged"]) for r in rows))}


def write_report(sweep, out: str, heatmap_axes: tuple[str, str] | None = None) -> list[dict]:
    """results.csv, points.csv, summary.md and heatmap.png (grid) / points.png (named points) from the run files."""
    axes = sweep.axes
    rows = []
    for r in range(sweep.num_runs):
        with open(os.path.join(out, "runs", f"run_{r:05d}.json")) as f:
            rows.append(run_row(json.load(f), axes))
    columns = (*axes, *RESULT_COLUMNS)
    atomic_write(os.path.join(out, "results.csv"), csv_text(columns, [[row[c] for c in columns] for row in rows]))

    points, names = sweep.points, sweep.point_names
    hyp = [sweep.run_hypers(p * sweep.seeds) for p in range(len(points))]
    per_point = []
    for p, point in enumerate(points):
        st = point_stats([row for row in rows if row["point"] == p])
        per_point.append({"index": p, "name": names[p], "point": point, "hypers": hyp[p], **st})
    finite = lambda x, bad: x if x == x else bad  # a point without episodes (NaN) ranks last
    ranked = sorted(per_point, key=lambda s: (s["diverged"] > 0, -finite(s["success"]["mean"], -1.0),
                                              finite(s["crash"]["mean"], 2.0), -finite(s["return_auc_mean"], -1e30)))

    pcols = ("point", "point_name", *axes)
    point_rows = []
    for st in per_point:
        fields = {"point": st["index"], "point_name": st["name"], **{n: st["hypers"][n] for n in axes},
                  **stats_text.summary_csv_fields(st["success"], "success"), "success_std": st["success_std"],
                  "success_worst": st["success_worst"], **stats_text.summary_csv_fields(st["crash"], "crash"),
                  "crash_std": st["crash_std"], "probe_r2_heading_mean": st["heading_r2_mean"],
                  "return_auc_mean": st["return_auc_mean"], "diverged": st["diverged"]}
        pcols = tuple(fields)
        point_rows.append([fields[c] for c in pcols])
    atomic_write(os.path.join(out, "points.csv"), csv_text(pcols, point_rows))

    f2 = lambda x: "n/a" if x != x else f"{x:.2f}"
    kind = "grid points" if sweep.named is None else "points"
    lines = [f"# Sweep on {sweep.config.env} ({sweep.config.representation}): {len(points)} {kind} x "
             f"{sweep.seeds} seeds", "",
             f"Ranked by mean success rate over each run's last {WINDOW} training episodes (ties: lower crash ratio, "
             "higher return AUC; points with a diverged run last). Mean and IQM over seeds with 95% "
             "stratified-bootstrap intervals (rliable, percentile); std and worst seed over the finite seeds; "
             "heading probe R^2: the held-out R^2 of the ridge probe of heading error from the state on the "
             "arena's fixed probe set (after the last State-Net update, or at the end for a representation "
             "without updates). Per-seed values of every column are in results.csv; aggregates in points.csv.", ""]
    head = ["rank", "point", *axes, "success mean [95% CI]", "IQM [95% CI]", "std", "worst seed",
            "crash mean [95% CI]", "heading probe R^2", "return AUC", "diverged", "success per seed"]
    lines += ["| " + " | ".join(head) + " |",
              "| ---: | --- | " + " | ".join("---:" for _ in head[2:-1]) + " | --- |"]
    for rank, st in enumerate(ranked, 1):
        s_, c_ = st["success"], st["crash"]
        cells = [str(rank), st["name"], *(f"{st['hypers'][n]:g}" for n in axes),
                 stats_text.fmt_interval(s_["mean"], s_["mean_ci"]), stats_text.fmt_interval(s_["iqm"], s_["iqm_ci"]),
                 f2(st["success_std"]), f2(st["success_worst"]), stats_text.fmt_interval(c_["mean"], c_["mean_ci"]),
                 f2(st["heading_r2_mean"]), f2(st["return_auc_mean"]), str(st["diverged"]),
                 stats_text.fmt_per_seed(s_["per_seed"])]
        lines.append("| " + " | ".join(cells) + " |")
    best = ranked[0]
    settings = ", ".join(f"{n}={best['hypers'][n]:g}" for n in axes) or "the base hyperparameters"
    lines += ["", f"Best point: {best['name']} ({settings}; success "
              f"{stats_text.fmt_interval(best['success']['mean'], best['success']['mean_ci'])}, "
              f"{best['success']['n']} seeds)."]
    if sweep.named is None:
        lines.append("Best weights: " + ", ".join(f"{n}={best['point'][n]:g}" for n in axes) + ".")
    if sweep.seeds < stats.FEW_SEEDS:
        lines += ["", f"With {sweep.seeds} seeds per point the bootstrap intervals are coarse and tend to be "
                  "too narrow."]
    lines += ["", f"Wall time: {sum({row['chunk']: row['chunk_wall_s'] for row in rows}.values()):.1f} s of "
              f"chunk time on {jax.device_count()} x {jax.devices()[0].device_kind}."]
    atomic_write(os.path.join(out, "summary.md"), "\n".join(lines) + "\n")
    if sweep.named is None:
        legacy = [{"point": st["point"], "agg": {"success_rate": (st["success"]["mean"], st["success_std"])}}
                  for st in per_point]
        _heatmap(sweep, legacy, os.path.join(out, "heatmap.png"), heatmap_axes)
    else:
        _points_chart(sweep, per_point, os.path.join(out, "points.png"))
    return rows


def _points_chart(sweep, per_point, png):
    """Mean success per named point with its 95% interval, and each seed as a dot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(4.5, 0.8 * len(per_point) + 2), 4.2))
    for i, st in enumerate(per_point):
        s_ = st["success"]
        lo, hi = s_["mean_ci"]
        if s_["mean"] == s_["mean"]:
            ax.bar(i, s_["mean"], color="C0", alpha=0.6)
            if lo == lo and hi == hi:
                ax.errorbar(i, s_["mean"], yerr=[[s_["mean"] - lo], [hi - s_["mean"]]], color="k", capsize=4)
        seeds = np.array(s_["per_seed"], float)
        ax.plot(np.full(seeds.shape, i), seeds, "o", color="C1", ms=3)
    ax.set_xticks(range(len(per_point)), [st["name"] for st in per_point], rotation=30, ha="right")
    ax.set_ylabel(f"success rate (last {WINDOW} episodes)")
    ax.set_ylim(0, 1.02)
    ax.set_title(f"{sweep.config.env}: mean over {sweep.seeds} seeds, 95% CI, seeds as dots")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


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
