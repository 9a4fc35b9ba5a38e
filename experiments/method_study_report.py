"""Tables and curves of the reliability study (results/method_study/PLAN.md) from its sweep folders.

    python experiments/method_study_report.py select DIR [DIR ...] --out results/method_study
    python experiments/method_study_report.py choose DIR [DIR ...] --choose   # prints FOLDER|POINT|k=v ...

Each DIR is a sweep folder (or a folder of sweep folders); every (sweep folder, point) is one arm.
Writes <mode>_arms.json (per arm: per-seed success, crash and diagnostics, mean, IQM and 95%
stratified-bootstrap intervals, worst seed, probe scores; comparisons with the arm
`--baseline`, an independent bootstrap over each arm's seeds), <mode>_table.md and <mode>_curves.png.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os

import numpy as np
from scipy.stats import spearmanr

from rsprior_jax import stats, stats_text

PROBES = ("probe_r2_x", "probe_r2_y", "probe_r2_cos", "probe_r2_sin", "probe_r2_distance", "probe_r2_heading")


def _sweep_dirs(paths):
    out = []
    for p in paths:
        if os.path.isfile(os.path.join(p, "sweep.json")):
            out.append(p)
        else:
            out += sorted(os.path.dirname(f) for f in glob.glob(os.path.join(p, "*", "sweep.json")))
    return out


def _num(x):
    return float("nan") if x is None else float(x)


def load_arms(paths):
    """{arm name: [run dict, ...] ordered by seed}; arm = sweep folder name / point name."""
    arms = {}
    for d in _sweep_dirs(paths):
        for f in sorted(glob.glob(os.path.join(d, "runs", "run_*.json"))):
            with open(f) as fh:
                run = json.load(fh)
            point = run.get("point_name", run.get("point"))
            name = _arm(os.path.basename(os.path.normpath(d)), point)
            arms.setdefault(name, []).append(run)
    return {k: sorted(v, key=lambda r: r["seed"]) for k, v in arms.items()}


def _arm(folder, point):
    """An arm's name: the sweep folder, and the point unless it is the default."""
    return folder + ("" if point in ("default", 0, None) else f"/{point}")


def _manifests(paths):
    """(sweep folder name, its sweep.json) for each sweep folder under `paths`."""
    for d in _sweep_dirs(paths):
        with open(os.path.join(d, "sweep.json")) as f:
            yield os.path.basename(os.path.normpath(d)), json.load(f)


def points_of(paths):
    """{arm name: (static folder key, point name, {hyper: value})} from each sweep folder's sweep.json."""
    return {_arm(folder, name): (folder.removeprefix("select_"), name, values)
            for folder, manifest in _manifests(paths) for name, values in manifest.get("points", [])}


def unfinished(paths, arms):
    """Arms named by the sweep folders' sweep.json (every point of every sweep) that lack some of its seeds,
    as 'arm (runs/seeds)'."""
    out = []
    for folder, manifest in _manifests(paths):
        for name, _ in manifest.get("points", []) or [("default", {})]:
            n = len(arms.get(_arm(folder, name), []))
            if n < manifest["seeds"]:
                out.append(f"{_arm(folder, name)} ({n}/{manifest['seeds']})")
    return out


def choose(summary, excluded=("select_camera_only",)):
    """The plan's rule: highest worst-seed success among arms with mean success >= 0.85 (ties by mean);
    if none qualifies, the arm with the highest worst seed. Camera-only arms do not qualify."""
    arms = {k: v for k, v in summary.items() if k.split("/")[0] not in excluded}
    qualified = {k: v for k, v in arms.items() if v["success"]["mean"] >= 0.85} or arms
    return max(qualified, key=lambda k: (qualified[k]["worst_success"], qualified[k]["success"]["mean"]))


def arm_summary(runs):
    success = np.array([_num(r["success_rate"]) for r in runs])
    crash = np.array([_num(r["crash_ratio"]) for r in runs])
    out = {"seeds": [r["seed"] for r in runs], "success": stats.summarize_seeds(success),
           "crash": stats.summarize_seeds(crash), "worst_success": float(np.nanmin(success)),
           "std_success": float(np.nanstd(success)), "hypers": runs[0].get("hypers", {})}
    diags = {}
    for k in sorted({k for r in runs for k in (r.get("diagnostics") or {})}):
        diags[k] = [_num((r.get("diagnostics") or {}).get(k)) for r in runs]
    out["diagnostics"] = diags
    out["probe"] = {k: float(np.nanmean(diags[k])) if k in diags and np.isfinite(diags[k]).any() else None
                    for k in PROBES}
    if "probe_r2_heading" in diags and np.isfinite(diags["probe_r2_heading"]).sum() >= 3:
        rho = spearmanr(diags["probe_r2_heading"], success, nan_policy="omit").statistic
        out["spearman_heading_success"] = None if rho != rho else float(rho)
    out["success_curve"] = [r.get("success_curve") for r in runs]
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", help="select or report (names the output files)")
    p.add_argument("dirs", nargs="+")
    p.add_argument("--out", default="results/method_study")
    p.add_argument("--baseline", default="dynamic", help="arm the others are compared with")
    p.add_argument("--choose", action="store_true", help="print the arm the plan's choice rule picks and stop")
    p.add_argument("--expect", default="", help="with --choose: comma-separated sweep folders that must all be there")
    args = p.parse_args(argv)
    arms = load_arms(args.dirs)
    if not arms:
        raise SystemExit(f"no finished sweep runs under {args.dirs}")
    summary = {name: arm_summary(runs) for name, runs in arms.items()}
    if args.choose:
        found = {folder for folder, _ in _manifests(args.dirs)}
        missing = [f"{e} (no sweep.json)" for e in args.expect.split(",") if e and e not in found]
        missing += unfinished(args.dirs, arms)
        if missing:  # the rule is over every arm of the plan: no choice from a part of them
            raise SystemExit("no choice: not every arm finished its seeds: " + ", ".join(missing))
        arm = choose(summary)
        folder, point, values = points_of(args.dirs)[arm]
        print(f"{folder}|{point}|" + " ".join(f"{k}={v:g}" for k, v in values.items()))
        return
    base = summary.get(args.baseline)
    for name, s in summary.items():
        if base is not None and name != args.baseline:
            s["vs_baseline"] = stats.compare(s["success"]["per_seed"], base["success"]["per_seed"])
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, f"{args.mode}_arms.json"), "w") as f:
        json.dump(summary, f, indent=1, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x)

    fmt = lambda v: "-" if v is None or v != v else f"{v:.2f}"
    lines = [f"| arm | n | success mean [95% CI] | IQM | std | worst | crash mean [95% CI] | P(arm > {args.baseline}) "
             "| R2 heading | R2 cos/sin yaw | R2 distance | per-seed success |",
             "| --- | ---: | --- | ---: | ---: | ---: | --- | ---: | ---: | --- | ---: | --- |"]
    for name, s in sorted(summary.items(), key=lambda kv: -kv[1]["success"]["mean"]):
        sc, cr, pr = s["success"], s["crash"], s["probe"]
        pi = s.get("vs_baseline", {}).get("prob_improvement")
        cells = [name, str(sc["n"]), stats_text.fmt_interval(sc["mean"], sc["mean_ci"]), fmt(sc["iqm"]),
                 fmt(s["std_success"]), fmt(s["worst_success"]), stats_text.fmt_interval(cr["mean"], cr["mean_ci"]),
                 fmt(pi), fmt(pr["probe_r2_heading"]), f"{fmt(pr['probe_r2_cos'])}/{fmt(pr['probe_r2_sin'])}",
                 fmt(pr["probe_r2_distance"]), ", ".join(f"{v:.2f}" for v in sc["per_seed"])]
        lines.append("| " + " | ".join(cells) + " |")
    table = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, f"{args.mode}_table.md"), "w") as f:
        f.write(table)
    print(table)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(9, 5))
    for name, s in sorted(summary.items()):
        curves = [c for c in s["success_curve"] if c]
        if not curves:
            continue
        c = np.array(curves, float)
        mean, lo, hi = stats.curve_band(c, 1)
        x = (np.arange(c.shape[1]) + 1) * 50
        ax.plot(x, mean, label=name)
        ax.fill_between(x, lo, hi, alpha=0.15)
    ax.set_xlabel("episode")
    ax.set_ylabel("success rate (50-episode windows), mean and 95% bootstrap band")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, f"{args.mode}_curves.png"), dpi=110)


if __name__ == "__main__":
    main()
