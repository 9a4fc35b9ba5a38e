"""The reproduction's outputs: ``REPORT.md`` with its figures and configs, and ``summary.json``.

``summary.json`` carries the earlier sittings' entries (results, analyses, the transfer check,
one record per call), less those of runs whose evaluation has changed since, so that a
reproduction made over several calls ends with one whole report. Beside the per-seed values it
holds ``aggregates`` (per run: ``stats.summarize_seeds`` of each field of ``AGGREGATED`` and
``ANALYSIS_AGGREGATED``: mean and IQM with 95% stratified-bootstrap intervals), ``seeds`` (the
base seed, the rule that makes each run's key, the run indices of every experiment),
``statistics`` (how the intervals were made) and, once the report is written, ``claims`` (the
rows of the claims table, ``drivers.claims``).
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from rsprior_jax import rundir, stats, stats_text
from rsprior_jax.drivers import claims as K
from rsprior_jax.drivers import experiments as X

# Studies whose runs get the representation analysis (PCA, t-SNE, GTC, KNN-MSE, robustness).
ANALYSED = ("baselines", "arenas", "rewards", "multi_target", "robustness", "state_dim", "modalities", "priors")
# eval.json fields (per-seed values) aggregated for every run, and analysis fields for every analysed run.
AGGREGATED = ("last_success", "last_crash", "eval_success", "eval_crash", "return_auc")
ANALYSIS_AGGREGATED = ("own_rollouts.n_components", "probe_set.n_components")
SEED_RULE = ("run i of an experiment of N seeds starts from jax.random.split(jax.random.PRNGKey(base_seed), N)[i]; "
             "its final greedy evaluation from PRNGKey(base_seed + 1); the analysis rollouts from PRNGKey(0)")
STATISTICS = {"method": "rliable stratified bootstrap over seeds, percentile intervals", "reps": stats.DEFAULT_REPS,
              "seed": stats.DEFAULT_SEED, "confidence": stats.CONFIDENCE,
              "aggregates": "mean and IQM (25% trimmed mean) over the seeds of one experiment"}


def unchanged(prev: dict, name: str, result: dict) -> bool:
    """True if the earlier summary ``prev`` holds run ``name`` with the evaluation ``result`` (its analysis holds)."""
    drop = lambda r: {k: v for k, v in r.items() if k != "wall_s"}
    return name in prev.get("results", {}) and drop(prev["results"][name]) == drop(result)


def _summarize(values) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in stats.summarize_seeds(values).items()}


def aggregates(results: dict, analyses: dict, prev: dict | None = None) -> dict:
    """{run: {field: ``stats.summarize_seeds`` of its per-seed values}} for ``AGGREGATED`` (every run) and
    ``ANALYSIS_AGGREGATED`` (analysed runs). An entry of `prev` with the same per-seed values is reused."""
    prev = prev or {}
    table = {"results": results, "analyses": analyses}
    out = {}
    for name in results:
        fields = {f: [np.nan if v is None else float(v) for v in results[name][f]] for f in AGGREGATED
                  if f in results[name]}
        for f in ANALYSIS_AGGREGATED:
            try:
                fields[f] = K.per_seed(table, name, f)
            except KeyError:
                pass
        out[name] = {}
        for f, values in fields.items():
            old = prev.get(name, {}).get(f)
            same = old is not None and np.array_equal(np.asarray(old["per_seed"], float), values, equal_nan=True)
            out[name][f] = old if same else _summarize(values)
    return out


def seeds_record(results: dict, base_seed: int) -> dict:
    """The reproduction's seeds: base seed, the key rule and each run's seed indices."""
    return {"base_seed": base_seed, "rule": SEED_RULE,
            "per_experiment": {name: list(range(len(r["last_success"]))) for name, r in results.items()}}


def write_summary(out, results, analyses, transfer, alias, args, sitting, prev) -> list:
    """``out/summary.json``: this call's entries over the earlier sittings' ones; returns the sittings' records."""
    still = lambda name: name not in results or unchanged(prev, name, results[name])
    kept = {k: v for k, v in prev.get("analyses", {}).items() if still(k)}
    old = prev.get("transfer") or {}
    old_transfer = old if old.get("run") and still(old["run"]) else None  # one without its run's name is not kept
    sittings = prev.get("sittings", []) + [sitting]
    all_results, all_analyses = {**prev.get("results", {}), **results}, {**kept, **analyses}
    rundir.atomic_write(os.path.join(out, "summary.json"), json.dumps(
        {"results": all_results, "analyses": all_analyses,
         "aggregates": aggregates(all_results, all_analyses, prev.get("aggregates")),
         "seeds_used": seeds_record(all_results, args.seed), "statistics": STATISTICS,
         "claims": prev.get("claims", []),  # rewritten with the report; kept meanwhile to reuse its rows
         "transfer": transfer or old_transfer, "alias": {**prev.get("alias", {}), **alias}, "sittings": sittings,
         "wall_s": sitting["wall_s"], "device": sitting["device"], "preset": args.preset, "seed": args.seed,
         "seeds": args.seeds, "episodes": args.episodes, "analysis_episodes": args.analysis_episodes},
        indent=2, default=float))
    return sittings


# ---- REPORT.md ------------------------------------------------------------------------------

def _ci(agg: dict | None, which: str = "mean", digits: int = 2) -> str:
    return "-" if agg is None else stats_text.fmt_interval(agg[which], agg[f"{which}_ci"], digits)


def _range(sp: dict | None, digits: int = 2) -> str:
    """'median [min, max]' of an ``analysis.seeds.spread``."""
    if not sp or sp.get("median") is None:
        return "-"
    return f"{sp['median']:.{digits}f} [{sp['min']:.{digits}f}, {sp['max']:.{digits}f}]"


def _ints(values) -> str:
    return ", ".join("-" if v is None else f"{v:g}" for v in values)


def _strongest(source: dict, top: int = 2) -> str:
    """Per component kept by at least half the seeds: the `top` ground-truth columns by median |r| over seeds."""
    k = int(np.ceil(source["n_components"]["median"] or 0))
    parts = []
    for pc, row in list(source["correlations"].items())[:k]:
        best = sorted(((n, sp) for n, sp in row.items() if sp["median"] is not None), key=lambda t: -t[1]["median"])
        parts.append(f"{pc}: " + ", ".join(f"{n} {_range(sp)}" for n, sp in best[:top]))
    return "; ".join(parts) or "-"


def _analysis_lines(names, alias, analyses, aggs) -> list[str]:
    lines = ["Representation analysis of every seed on two sources: **probe set** (the arena's fixed "
             "random-exploration observations, the same for every run) and **own rollouts** (each seed's greedy "
             "rollouts). Components by the PCA rule; per seed, then mean [95% CI]; the other columns are "
             "median [min, max] over seeds (|r| for correlations: a component's sign is arbitrary).", "",
             "| experiment | source | PCA components per seed | components mean [95% CI] | GTC mean | KNN-MSE | "
             "ridge R^2 distance | ridge R^2 heading error | strongest correlations of the kept PCs, \\|r\\| |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for name in names:
        a = analyses[alias[name]]
        for source in ("probe_set", "own_rollouts"):
            if source not in a:
                continue
            s = a[source]
            lines.append(
                f"| {name} | {s['label']} | {_ints(s['n_components']['per_seed'])} | "
                f"{_ci(aggs.get(alias[name], {}).get(f'{source}.n_components'))} | {_range(s['gtc_mean'])} | "
                f"{_range(s['knn_mse'], 4)} | {_range(s['ridge_r2'].get('distance'))} | "
                f"{_range(s['ridge_r2'].get('heading_error'))} | {_strongest(s)} |")
    return lines + [""]


def _robustness_lines(name, rob, run) -> list[str]:
    counts = ("tested", "running_when_lights_on")  # episodes per seed, not shares
    defs = rob.get("definitions", {})
    lines = [f"Lights off mid-episode ({name}, greedy rollouts): dark from {rob.get('dark_start_s', 0):.1f} s "
             f"for {rob.get('dark_seconds', 0):.1f} s; shares: mean [95% CI] over seeds, counts: mean +- std.", "",
             "| quantity | value | per seed | meaning |", "| --- | ---: | --- | --- |"]
    for k in rob:
        if not k.endswith("_mean"):
            continue
        q = k.removesuffix("_mean")
        per = [np.nan if v is None else v for v in rob.get(q, [])]
        if q in counts:
            value = f"{rob[k]:.1f} +- {rob.get(q + '_std', 0):.1f}"
        else:
            value = _ci(_summarize(per), digits=3)
        lines.append(f"| {q.replace('_', ' ')} | {value} | {stats_text.fmt_per_seed(per)} | {defs.get(q, '')} |")
    return lines + ["", f"![trajectories](analysis/{run}/robustness.png)", ""]


def write_report(out, studies, alias, runs, results, analyses, transfer, args, sittings):
    """``out/REPORT.md`` (the claims table; per study a table with intervals, learning curves and the
    representation analysis), its figures and ``out/configs/``; adds ``claims`` to ``out/summary.json``.

    ``results``/``analyses`` hold every run (and analysed run) of ``runs``; ``sittings`` are
    ``summary.json``'s records of the calls that made them, this one last; ``summary.json`` was
    written (``write_summary``) with them.
    """
    from rsprior_jax.drivers import plots

    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    aggs = summary["aggregates"]
    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    now = sittings[-1]
    # The calls that trained, analysed or checked something of it (not the reruns that only reported).
    sittings = [x for x in sittings if x.get("worked", True)] or [now]
    names_run = list(dict.fromkeys(alias[n] for s in studies for n in X.STUDIES[s]))
    counts = sorted({len(results[n]["last_success"]) for n in names_run})
    lines = ["# Reproduction report", "",
             f"Preset `{args.preset}`, {' / '.join(map(str, counts))} seeds per experiment (run indices 0 ... N-1), "
             f"base seed {args.seed}: {SEED_RULE}. Device {now['device']}. Wall time of this call "
             f"{now['wall_s']:.0f} s with {now['jobs']} experiment(s) at a time (training, analysis and report); "
             f"the experiments' own training wall times sum to {sum(r['wall_s'] for r in results.values()):.0f} s. "
             + (f"The runs and analyses were made over {len(sittings)} calls of "
                f"{', '.join('%.0f' % s['wall_s'] for s in sittings)} s, "
                f"{sum(s['wall_s'] for s in sittings):.0f} s in all. " if len(sittings) > 1 else ""), "",
             "Success and crash are over each seed's last 100 training episodes (epsilon-greedy); 'greedy' is the "
             "final evaluation; return AUC is the mean episode return over all training episodes. Every aggregate "
             f"is over seeds: mean or IQM with its 95% interval ({STATISTICS['method']}, {stats.DEFAULT_REPS} "
             f"resamples, seed {stats.DEFAULT_SEED}); the per-seed values are listed and in `summary.json` "
             "(`results`, `aggregates`).", "",
             f"Studies: {', '.join(studies)} ({len(studies)} of {len(X.STUDIES)}; the others: "
             f"{', '.join(s for s in X.STUDIES if s not in studies) or 'none'}).", ""]
    table = {"results": results, "analyses": analyses, "alias": alias}
    rows, untested = K.evaluate(table, [c for c in X.CLAIMS if c["study"] in studies],
                                previous=summary.get("claims", []))
    untested += [c for c in X.CLAIMS if c["study"] not in studies]  # their studies are not in this report
    lines += ["## Claims", "", K.markdown(rows, untested)]
    probes = {a["env"]: a["probe_set"] for a in (analyses[n] for n in names_run if n in analyses) if "probe_set" in a}
    if probes:
        lines += ["Probe sets (one per arena, the same for every run and seed of it): "
                  + "; ".join(f"{env}: {p.get('size')} observations, seed {p.get('probe_seed')}, "
                              f"SHA-256 {str(p.get('fingerprint'))[:16]}" for env, p in probes.items()) + ".", ""]
    for study in studies:
        names = X.STUDIES[study]
        lines += [f"## {study}", "",
                  "| experiment | about | success mean [95% CI] | success IQM [95% CI] | crash mean [95% CI] | "
                  "crash IQM [95% CI] | greedy success mean [95% CI] | greedy crash mean [95% CI] | "
                  "return AUC mean [95% CI] | wall s |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for name in names:
            r, g = results[alias[name]], aggs[alias[name]]
            shared = '' if alias[name] == name else f' (= {alias[name]})'
            lines.append(f"| {name}{shared} | {X.EXPERIMENTS[name]['about']} | {_ci(g['last_success'])} | "
                         f"{_ci(g['last_success'], 'iqm')} | {_ci(g['last_crash'])} | {_ci(g['last_crash'], 'iqm')} | "
                         f"{_ci(g.get('eval_success'))} | {_ci(g.get('eval_crash'))} | "
                         f"{_ci(g.get('return_auc'), digits=1)} | {r['wall_s']:.0f} |")
        lines += ["", "| experiment | per-seed success | per-seed crash | per-seed greedy success |",
                  "| --- | --- | --- | --- |"]
        for name in names:
            r = results[alias[name]]
            seeds = stats_text.fmt_per_seed
            lines.append(f"| {name} | {seeds(r['last_success'])} | {seeds(r['last_crash'])} "
                         f"| {seeds(r.get('eval_success', []))} |")
        curves = {name: rundir.read_episodes(os.path.join(args.runs_dir, alias[name])) for name in names}
        png = f"{study}_curves.png"
        plots.compare_curves(curves, os.path.join(fig_dir, png), title=study)
        lines += ["", f"![{study} learning curves](figures/{png}) (mean over seeds per {plots.CURVE_WINDOW} "
                      "episodes, 95% bootstrap band)", ""]
        if study == "state_dim":
            dims = [X.experiment(n, args.preset)[0].state_dim for n in names]
            crash = [aggs[alias[n]]["last_crash"] for n in names]
            means = np.array([c["mean"] for c in crash])
            err = np.array([[m - c["mean_ci"][0], c["mean_ci"][1] - m] for m, c in zip(means, crash)]).T
            plots.errorbar_plot(dims, means, err, os.path.join(fig_dir, "crash_vs_state_dim.png"),
                                "state dimension n", "crash ratio (last 100 episodes)",
                                "crash ratio vs n: mean, 95% CI over seeds", log_x=True)
            lines += ["![crash ratio vs n](figures/crash_vs_state_dim.png)", ""]
        shown = [n for n in names if alias[n] in analyses]
        if shown and study in ANALYSED:
            lines += _analysis_lines(shown, alias, analyses, aggs)
            for name in shown:
                rel = os.path.join("analysis", alias[name])
                figs = sorted(f for f in os.listdir(os.path.join(out, rel)) if f.endswith((".png", ".csv")))
                lines.append(f"{name}: " + ", ".join(f"[{f}]({rel}/{f})" for f in figs))
            lines.append("")
        if study == "robustness":
            for name in names:
                rob = analyses.get(alias[name], {}).get("robustness")
                if rob:
                    lines += _robustness_lines(name, rob, alias[name])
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
    summary.update(claims=rows, claims_untested=[c["claim"] for c in untested])
    rundir.atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2, default=float))
    rundir.atomic_write(os.path.join(out, "REPORT.md"), "\n".join(lines) + "\n")


def device_name() -> str:
    import jax
    d = jax.devices()[0]
    return f"{jax.device_count()} x {d.device_kind} ({d.platform}), jax {jax.__version__}"


