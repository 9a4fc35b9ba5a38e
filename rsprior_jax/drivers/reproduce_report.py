"""The reproduction's outputs: ``REPORT.md`` with its figures and configs, and ``summary.json``.

``summary.json`` carries the earlier sittings' entries (results, analyses, the transfer check,
one record per call), less those of runs whose evaluation has changed since, so that a
reproduction made over several calls ends with one whole report.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from rsprior_jax import rundir
from rsprior_jax.drivers import experiments as X

# Studies whose runs get the representation analysis (PCA, t-SNE, GTC, KNN-MSE, robustness).
ANALYSED = ("baselines", "arenas", "rewards", "multi_target", "robustness", "state_dim", "modalities", "priors")


def unchanged(prev: dict, name: str, result: dict) -> bool:
    """True if the earlier summary ``prev`` holds run ``name`` with the evaluation ``result`` (its analysis holds)."""
    drop = lambda r: {k: v for k, v in r.items() if k != "wall_s"}
    return name in prev.get("results", {}) and drop(prev["results"][name]) == drop(result)


def write_summary(out, results, analyses, transfer, alias, args, sitting, prev) -> list:
    """``out/summary.json``: this call's entries over the earlier sittings' ones; returns the sittings' records."""
    still = lambda name: name not in results or unchanged(prev, name, results[name])
    kept = {k: v for k, v in prev.get("analyses", {}).items() if still(k)}
    old = prev.get("transfer") or {}
    old_transfer = old if old.get("run") and still(old["run"]) else None  # one without its run's name is not kept
    sittings = prev.get("sittings", []) + [sitting]
    rundir.atomic_write(os.path.join(out, "summary.json"), json.dumps(
        {"results": {**prev.get("results", {}), **results}, "analyses": {**kept, **analyses},
         "transfer": transfer or old_transfer, "alias": {**prev.get("alias", {}), **alias}, "sittings": sittings,
         "wall_s": sitting["wall_s"], "device": sitting["device"], "preset": args.preset, "seed": args.seed,
         "seeds": args.seeds, "episodes": args.episodes, "analysis_episodes": args.analysis_episodes},
        indent=2, default=float))
    return sittings


def _ms(values, digits=3):
    values = [v for v in np.atleast_1d(values) if v == v]
    return f"{np.mean(values):.{digits}f} +- {np.std(values):.{digits}f}" if values else "-"


def write_report(out, studies, alias, runs, results, analyses, transfer, args, sittings):
    """``out/REPORT.md`` (a table, learning curves and analysis links per study), its figures and ``out/configs/``.

    ``results``/``analyses`` hold every run (and analysed run) of ``runs``; ``sittings`` are
    ``summary.json``'s records of the calls that made them, this one last.
    """
    from rsprior_jax.drivers import plots

    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    now = sittings[-1]
    # The calls that trained, analysed or checked something of it (not the reruns that only reported).
    sittings = [x for x in sittings if x.get("worked", True)] or [now]
    lines = ["# Reproduction report", "",
             f"Preset `{args.preset}`, {args.seeds or 'preset'} seeds per experiment, base seed {args.seed}; "
             f"device {now['device']}. Wall time of this call {now['wall_s']:.0f} s with {now['jobs']} experiment(s) "
             f"at a time (training, analysis and report); the experiments' own training wall times sum to "
             f"{sum(r['wall_s'] for r in results.values()):.0f} s. "
             + (f"The runs and analyses were made over {len(sittings)} calls of "
                f"{', '.join('%.0f' % s['wall_s'] for s in sittings)} s, "
                f"{sum(s['wall_s'] for s in sittings):.0f} s in all. " if len(sittings) > 1 else "")
             + "Success and crash are over each seed's last 100 training episodes (epsilon-greedy); "
             "'greedy' is the final evaluation; return AUC is the mean episode return over all training episodes; "
             "+- is the std over seeds.", "",
             f"Studies: {', '.join(studies)} ({len(studies)} of {len(X.STUDIES)}; the others: "
             f"{', '.join(s for s in X.STUDIES if s not in studies) or 'none'}).", ""]
    for study in studies:
        names = X.STUDIES[study]
        lines += [f"## {study}", "",
                  "| experiment | about | success | crash | return AUC | greedy success | greedy crash | wall s |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for name in names:
            r = results[alias[name]]
            shared = '' if alias[name] == name else f' (= {alias[name]})'
            lines.append(f"| {name}{shared} | {X.EXPERIMENTS[name]['about']} | "
                         f"{_ms(r['last_success'])} | {_ms(r['last_crash'])} | {_ms(r['return_auc'], 1)} | "
                         f"{_ms(r['eval_success'])} | {_ms(r['eval_crash'])} | {r['wall_s']:.0f} |")
        curves = {name: rundir.read_episodes(os.path.join(args.runs_dir, alias[name])) for name in names}
        png = f"{study}_curves.png"
        plots.compare_curves(curves, os.path.join(fig_dir, png), title=study)
        lines += ["", f"![{study} learning curves](figures/{png})", ""]
        if study == "state_dim":
            dims = [X.experiment(n, args.preset)[0].state_dim for n in names]
            crash = [results[alias[n]]["last_crash"] for n in names]
            plots.errorbar_plot(dims, [np.mean(c) for c in crash], [np.std(c) for c in crash],
                                os.path.join(fig_dir, "crash_vs_state_dim.png"), "state dimension n",
                                "crash ratio (last 100 episodes)", "crash ratio vs n", log_x=True)
            lines += ["![crash ratio vs n](figures/crash_vs_state_dim.png)", ""]
        shown = [n for n in names if alias[n] in analyses]
        if shown and study in ANALYSED:
            lines += ["| experiment | PCA components | GTC mean | KNN-MSE | strongest correlations of the kept PCs |",
                      "| --- | ---: | ---: | ---: | --- |"]
            for name in shown:
                a = analyses[alias[name]]
                lines.append(f"| {name} | {a['n_components']} | {a['gtc_mean']:.3f} | {a['knn_mse']:.4f} | "
                             f"{_corr_text(a)} |")
            lines.append("")
            for name in shown:
                rel = os.path.join("analysis", alias[name])
                figs = sorted(f for f in os.listdir(os.path.join(out, rel)) if f.endswith(".png"))
                lines.append(f"{name}: " + ", ".join(f"[{f}]({rel}/{f})" for f in figs))
            lines.append("")
        if study == "robustness":
            for name in names:
                rob = analyses.get(alias[name], {}).get("robustness")
                if rob:
                    counts = ("tested", "running_when_lights_on")  # episodes per seed, not shares
                    defs = rob.get("definitions", {})
                    lines += [f"Lights off mid-episode ({name}, greedy rollouts): "
                              f"dark from {rob.get('dark_start_s', 0):.1f} s "
                              f"for {rob.get('dark_seconds', 0):.1f} s; mean +- std over seeds.", "",
                              "| quantity | value | meaning |", "| --- | ---: | --- |"]
                    for k, v in rob.items():
                        if k.endswith("_mean"):
                            q, d = k.removesuffix("_mean"), (1 if k.removesuffix("_mean") in counts else 3)
                            lines.append(f"| {q.replace('_', ' ')} | {v:.{d}f} +- {rob.get(q + '_std', 0):.{d}f} | "
                                         f"{defs.get(q, '')} |")
                    lines += ["", f"![trajectories](analysis/{alias[name]}/robustness.png)", ""]
        if study == "transfer" and transfer:
            lines += [f"Exported `{transfer['file']}` ({transfer['bytes']} bytes) from {transfer['env']}: "
                      f"`policy.load(...).act(image, scan)` agrees with the trainer's greedy action on "
                      f"{transfer['agree']}/{transfer['observations']} observations; "
                      f"{transfer['act_latency_ms']:.2f} ms per call.", ""]
    lines += ["## Configs", "", "Each experiment's static config and hyperparameters: `configs/NAME.json`.", ""]
    cfg_dir = os.path.join(out, "configs")
    os.makedirs(cfg_dir, exist_ok=True)
    for name, (cfg, hyp, about) in runs.items():
        rundir.atomic_write(os.path.join(cfg_dir, f"{name}.json"), json.dumps(
            {"about": about, "config": dataclasses.asdict(cfg), "hypers": {k: float(v) for k, v in hyp.items()}},
            indent=2, default=str))
    rundir.atomic_write(os.path.join(out, "REPORT.md"), "\n".join(lines) + "\n")
def _corr_text(a, top=2):
    parts = []
    for pc, row in list(a.get("correlations", {}).items())[:max(1, a["n_components"])]:
        best = sorted(row.items(), key=lambda kv: -abs(kv[1]))[:top]
        parts.append(f"{pc}: " + ", ".join(f"{k} {v:+.2f}" for k, v in best))
    return "; ".join(parts)


def device_name() -> str:
    import jax
    d = jax.devices()[0]
    return f"{jax.device_count()} x {d.device_kind} ({d.platform}), jax {jax.__version__}"


