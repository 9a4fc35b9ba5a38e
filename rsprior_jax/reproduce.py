"""Every study of the SPEC's section 4 in one command, with a Markdown report.

    python -m rsprior_jax.reproduce [--preset tiny] [--seeds 3] [--studies modalities,priors,...]

Each experiment of ``config.EXPERIMENTS`` the chosen studies need (``config.STUDIES``) is one
run folder under ``--runs-dir`` trained with all its seeds at once (``runner.train``); runs
with the same config and hyperparameters (``state_dim_5`` and ``priors_reward``) are trained
once. A finished run (``eval.json`` present) is skipped on a rerun and an interrupted one is
resumed from its last checkpoint (written every 120 s and on SIGINT/SIGTERM). The analysis
(``rsprior_jax.analysis.analyze_run``: PCA, correlations, t-SNE, GTC, KNN-MSE, lights-off
robustness) runs on the runs whose representation the studies examine, the transfer study
exports a run and checks the exported policy against the trainer's greedy actions, and
``--out`` (default ``reports/``) receives ``REPORT.md``, ``summary.json``, the figures and
each experiment's config.

The reproduction can be made in several sittings (e.g. one study group per device call):
a finished run needs only its small files (``eval.json``, ``wall.json``, ``episodes.csv``;
not its checkpoints) to be skipped, and an analysis or transfer check already in
``--out/summary.json`` is kept, not redone, while its run's ``eval.json`` is unchanged (same
preset, seed and analysis episodes). ``summary.json`` keeps the earlier sittings' entries,
so a last call with every study writes the whole report.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import time

import numpy as np

from rsprior_jax import config as C

# Studies whose runs get the representation analysis (PCA, t-SNE, GTC, KNN-MSE, robustness).
ANALYSED = ("baselines", "arenas", "rewards", "multi_target", "robustness", "state_dim", "modalities", "priors")


def _key(cfg, hypers):
    return json.dumps([dataclasses.asdict(cfg), {k: float(v) for k, v in hypers.items()}], sort_keys=True, default=str)


def plan(studies, preset, **overrides) -> tuple[dict, dict]:
    """-> ({experiment: run name}, {run name: (config, hypers, about)}); identical configs share a run."""
    unknown = [s for s in studies if s not in C.STUDIES]
    if unknown:
        raise ValueError(f"unknown stud(y/ies) {', '.join(unknown)}; use some of {', '.join(C.STUDIES)}.")
    # Names are decided over every study in one fixed order, so that a shared config runs under
    # the same name whichever studies a call asks for (sittings then share their runs).
    alias, every, seen = {}, {}, {}
    for study in C.STUDIES:
        for name in C.STUDIES[study]:
            if name in alias:
                continue
            cfg, hyp = C.experiment(name, preset, **overrides)
            k = _key(cfg, hyp)
            if k in seen:
                alias[name] = seen[k]
                continue
            seen[k] = alias[name] = name
            every[name] = (cfg, hyp, C.EXPERIMENTS[name]["about"])
    wanted = [name for study in studies for name in C.STUDIES[study]]
    return {n: alias[n] for n in wanted}, {r: every[r] for r in dict.fromkeys(alias[n] for n in wanted)}


def _train_all(runs, runs_dir, seed, progress, log):
    from rsprior_jax import runner

    results = {}
    for i, (name, (cfg, hyp, about)) in enumerate(runs.items(), 1):
        folder = os.path.join(runs_dir, name)
        wall_file = os.path.join(folder, "wall.json")
        resume = os.path.isfile(os.path.join(folder, "config.json"))
        if resume and runner.load_config(folder) != (cfg, {k: float(v) for k, v in hyp.items()}, seed):
            raise ValueError(f"run folder {folder!r} holds another config or seed than experiment {name!r}; "
                             "remove it or use another --runs-dir.")
        if os.path.isfile(os.path.join(folder, "eval.json")) and os.path.isfile(wall_file):
            log(f"[{i}/{len(runs)}] {name}: done before, skipped")
        else:
            log(f"[{i}/{len(runs)}] {name}: {about} ({'resuming' if resume else f'{cfg.num_seeds} seeds'})")
            before = json.load(open(wall_file))["wall_s"] if os.path.isfile(wall_file) else 0.0
            t0 = time.perf_counter()
            summary = runner.train(None if resume else cfg, None if resume else hyp, folder, seed=seed, resume=resume,
                                   overwrite=not resume, progress=progress, log=log, keep_checkpoints=1)
            runner._atomic_write(wall_file, json.dumps({"wall_s": before + time.perf_counter() - t0}))
            if summary.get("stopped"):
                raise KeyboardInterrupt
        with open(os.path.join(folder, "eval.json")) as f:
            results[name] = json.load(f)
        with open(wall_file) as f:
            results[name]["wall_s"] = json.load(f)["wall_s"]
    return results


def _transfer(folder, out, log, n=32):
    """Export seed 0 of `folder`, reload it with ``policy.load`` and compare its actions with the trainer's."""
    import jax
    import jax.numpy as jnp

    from rsprior_jax import export, policy, runner

    path = os.path.join(out, "policy.npz")
    export.export(folder, path, seed_index=0)
    pol = policy.load(path)
    trainer, runs, config, _, _ = runner.load_run(folder)
    one = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
    env = trainer.env
    state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(7), n))
    multi = env.num_targets > 1
    feats = trainer.policy_features(one(runs.s_params), state.obs, state.info["pose"], state.target)
    q = trainer.q_net.apply(one(runs.q_params), feats, state.target if multi else None)
    expected = np.asarray(jnp.argmax(q, -1))
    got = np.array([pol.act(np.asarray(state.obs["camera"][i]), np.asarray(state.obs["lidar"][i]),
                            target=np.asarray(state.target[i]) if multi else None,
                            pose=np.asarray(state.info["pose"][i])) for i in range(n)])
    t0 = time.perf_counter()
    for i in range(n):
        pol.act(np.asarray(state.obs["camera"][i]), np.asarray(state.obs["lidar"][i]),
                target=np.asarray(state.target[i]) if multi else None, pose=np.asarray(state.info["pose"][i]))
    latency = (time.perf_counter() - t0) / n
    log(f"transfer: exported policy agrees on {int((got == expected).sum())}/{n} observations")
    return {"file": os.path.basename(path), "bytes": os.path.getsize(path), "observations": n,
            "agree": int((got == expected).sum()), "act_latency_ms": latency * 1e3, "env": config.env}


def _previous(out, args) -> dict:
    """The earlier sittings' summary.json in ``out`` if it was made with the same settings, else {}."""
    path = os.path.join(out, "summary.json")
    if not os.path.isfile(path):
        return {}
    with open(path) as f:
        prev = json.load(f)
    keys = ("preset", "seed", "seeds", "episodes", "analysis_episodes")
    return prev if all(prev.get(k) == getattr(args, k) for k in keys) else {}


def _unchanged(prev, name, results) -> bool:
    """True if ``prev`` holds run ``name`` with the same evaluation as now (so its analysis still holds)."""
    drop = lambda r: {k: v for k, v in r.items() if k != "wall_s"}
    return name in prev.get("results", {}) and drop(prev["results"][name]) == drop(results[name])


def _drop_checkpoints(args, overrides, log):
    """Delete the checkpoints of finished runs whose analysis (and transfer check) any study needs are in summary.json."""
    alias, runs = plan(list(C.STUDIES), args.preset, **overrides)
    with open(os.path.join(args.out, "summary.json")) as f:
        summary = json.load(f)
    analysed = {alias[n] for s in ANALYSED for n in C.STUDIES[s]}
    transfer_run = alias[C.STUDIES["transfer"][0]]
    for name in runs:
        folder = os.path.join(args.runs_dir, name)
        ckpt = os.path.join(folder, "checkpoints")
        if not os.path.isdir(ckpt) or not os.path.isfile(os.path.join(folder, "eval.json")):
            continue
        if (name in analysed and name not in summary["analyses"]) or \
                (name == transfer_run and (summary.get("transfer") or {}).get("run") != name):
            continue
        shutil.rmtree(ckpt)
        log(f"{name}: checkpoints deleted (finished, analysed)")


def _ms(values, digits=3):
    values = [v for v in np.atleast_1d(values) if v == v]
    return f"{np.mean(values):.{digits}f} +- {np.std(values):.{digits}f}" if values else "-"


def write_report(out, studies, alias, runs, results, analyses, transfer, args, wall_s, prev=None):
    from rsprior_jax import plots

    fig_dir = os.path.join(out, "figures")
    os.makedirs(fig_dir, exist_ok=True)
    lines = ["# Reproduction report", "",
             f"Preset `{args.preset}`, {args.seeds or 'preset'} seeds per experiment, base seed {args.seed}; "
             f"device {_device()}; wall time of this call {wall_s:.0f} s (training, analysis and report; "
             f"the experiments' training wall times sum to {sum(r['wall_s'] for r in results.values()):.0f} s). "
             f"Success and crash are over each seed's last 100 training episodes (epsilon-greedy); "
             f"'greedy' is the final evaluation; return AUC is the mean episode return over all training episodes; "
             f"+- is the std over seeds.", "",
             f"Studies: {', '.join(studies)} ({len(studies)} of {len(C.STUDIES)}; the others: "
             f"{', '.join(s for s in C.STUDIES if s not in studies) or 'none'}).", ""]
    for study in studies:
        names = C.STUDIES[study]
        lines += [f"## {study}", "", "| experiment | about | success | crash | return AUC | greedy success | greedy crash | wall s |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for name in names:
            r = results[alias[name]]
            lines.append(f"| {name}{'' if alias[name] == name else f' (= {alias[name]})'} | {C.EXPERIMENTS[name]['about']} | "
                         f"{_ms(r['last_success'])} | {_ms(r['last_crash'])} | {_ms(r['return_auc'], 1)} | "
                         f"{_ms(r['eval_success'])} | {_ms(r['eval_crash'])} | {r['wall_s']:.0f} |")
        curves = {name: os.path.join(args.runs_dir, alias[name], "episodes.csv") for name in names}
        png = f"{study}_curves.png"
        plots.compare_curves(curves, os.path.join(fig_dir, png), title=study)
        lines += ["", f"![{study} learning curves](figures/{png})", ""]
        if study == "state_dim":
            dims = [C.experiment(n, args.preset)[0].state_dim for n in names]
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
                lines.append(f"| {name} | {a['n_components']} | {a['gtc_mean']:.3f} | {a['knn_mse']:.4f} | {_corr_text(a)} |")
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
                    lines += [f"Lights off mid-episode ({name}, greedy rollouts): dark from {rob.get('dark_start_s', 0):.1f} s "
                              f"for {rob.get('dark_seconds', 0):.1f} s; mean +- std over seeds.", "",
                              "| quantity | value | meaning |", "| --- | ---: | --- |"]
                    for k, v in rob.items():
                        if k.endswith("_mean"):
                            q, d = k.removesuffix("_mean"), (1 if k.removesuffix("_mean") in counts else 3)
                            lines.append(f"| {q.replace('_', ' ')} | {v:.{d}f} +- {rob.get(q + '_std', 0):.{d}f} | {defs.get(q, '')} |")
                    lines += ["", f"![trajectories](analysis/{alias[name]}/robustness.png)", ""]
        if study == "transfer" and transfer:
            lines += [f"Exported `{transfer['file']}` ({transfer['bytes']} bytes) from {transfer['env']}: "
                      f"`policy.load(...).act(image, scan)` agrees with the trainer's greedy action on "
                      f"{transfer['agree']}/{transfer['observations']} observations; {transfer['act_latency_ms']:.2f} ms per call.", ""]
    lines += ["## Configs", "", "Each experiment's static config and hyperparameters: `configs/NAME.json`.", ""]
    cfg_dir = os.path.join(out, "configs")
    os.makedirs(cfg_dir, exist_ok=True)
    from rsprior_jax.runner import _atomic_write

    for name, (cfg, hyp, about) in runs.items():
        _atomic_write(os.path.join(cfg_dir, f"{name}.json"), json.dumps(
            {"about": about, "config": dataclasses.asdict(cfg), "hypers": {k: float(v) for k, v in hyp.items()}},
            indent=2, default=str))
    _atomic_write(os.path.join(out, "REPORT.md"), "\n".join(lines) + "\n")
    # Earlier sittings' entries are kept, less those of runs that have changed since.
    prev = prev or {}
    still = lambda name: name not in results or _unchanged(prev, name, results)
    kept = {k: v for k, v in prev.get("analyses", {}).items() if still(k)}
    old = prev.get("transfer") or {}
    old_transfer = old if old.get("run") and still(old["run"]) else None  # one without its run's name is not kept
    _atomic_write(os.path.join(out, "summary.json"), json.dumps(
        {"results": {**prev.get("results", {}), **results}, "analyses": {**kept, **analyses},
         "transfer": transfer or old_transfer, "alias": {**prev.get("alias", {}), **alias}, "wall_s": wall_s,
         "device": _device(), "preset": args.preset, "seed": args.seed, "seeds": args.seeds, "episodes": args.episodes,
         "analysis_episodes": args.analysis_episodes},
        indent=2, default=float))


def _corr_text(a, top=2):
    parts = []
    for pc, row in list(a.get("correlations", {}).items())[:max(1, a["n_components"])]:
        best = sorted(row.items(), key=lambda kv: -abs(kv[1]))[:top]
        parts.append(f"{pc}: " + ", ".join(f"{k} {v:+.2f}" for k, v in best))
    return "; ".join(parts)


def _device():
    import jax
    d = jax.devices()[0]
    return f"{jax.device_count()} x {d.device_kind} ({d.platform}), jax {jax.__version__}"


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m rsprior_jax.reproduce", description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default", help="config preset of every experiment: default (GPU) or tiny (CPU)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per experiment (default: the preset's)")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--episodes", type=int, default=None, help="episode budget per run (default: the preset's)")
    p.add_argument("--studies", default=",".join(C.STUDIES), help=f"comma-separated studies (default all: {','.join(C.STUDIES)})")
    p.add_argument("--out", default="reports", help="report folder (default reports)")
    p.add_argument("--runs-dir", default=os.path.join("runs", "reproduce"), help="run folders (default runs/reproduce)")
    p.add_argument("--analysis-episodes", type=int, default=32, help="greedy episodes per seed for the analysis")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.add_argument("--drop-checkpoints", action="store_true",
                   help="after the report, delete the checkpoints of finished runs that no study needs any more "
                        "(their analysis and transfer check are in summary.json), for carrying the run folders")
    args = p.parse_args(argv)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    log = lambda msg: print(msg, flush=True)
    try:
        from rsprior_jax import enable_compile_cache
        enable_compile_cache()
        from rsprior_jax.analysis import analyze_run

        studies = [s.strip() for s in args.studies.split(",") if s.strip()]
        overrides = {k: v for k, v in (("num_seeds", args.seeds), ("episodes", args.episodes)) if v is not None}
        alias, runs = plan(studies, args.preset, **overrides)
        os.makedirs(args.out, exist_ok=True)
        t0 = time.perf_counter()
        results = _train_all(runs, args.runs_dir, args.seed, not args.no_progress, log)
        prev = _previous(args.out, args)
        analyses = {}
        wanted = sorted({alias[n] for s in studies if s in ANALYSED for n in C.STUDIES[s]})
        for name in wanted:
            dest = os.path.join(args.out, "analysis", name)
            if _unchanged(prev, name, results) and name in prev.get("analyses", {}) and os.path.isdir(dest):
                log(f"analysis of {name}: kept from the earlier report")
                analyses[name] = prev["analyses"][name]
                continue
            log(f"analysis of {name}")
            analyses[name] = analyze_run(os.path.join(args.runs_dir, name), episodes=args.analysis_episodes, out=dest,
                                         log=log)
            shutil.copy(os.path.join(args.runs_dir, name, "curves.png"), os.path.join(dest, "learning_curves.png"))
        transfer = None
        if "transfer" in studies:
            name = alias[C.STUDIES["transfer"][0]]
            kept = prev.get("transfer") or {}
            if kept.get("run") == name and _unchanged(prev, name, results) and os.path.isfile(os.path.join(args.out, kept["file"])):
                log(f"transfer check of {name}: kept from the earlier report")
                transfer = kept
            else:
                transfer = {**_transfer(os.path.join(args.runs_dir, name), args.out, log), "run": name}
        write_report(args.out, studies, alias, runs, results, analyses, transfer, args, time.perf_counter() - t0, prev)
        log(f"report: {os.path.join(args.out, 'REPORT.md')} ({time.perf_counter() - t0:.0f} s)")
        if args.drop_checkpoints:
            _drop_checkpoints(args, overrides, log)
        return 0
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"interrupted; rerun the same command to continue (finished runs are kept in {args.runs_dir}).")
        return 0


if __name__ == "__main__":
    sys.exit(main())
