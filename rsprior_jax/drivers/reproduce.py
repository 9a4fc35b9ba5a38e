"""Every study of the paper's experiments in one command, with a Markdown report.

    python -m rsprior_jax.reproduce [--preset tiny] [--seeds 10] [--studies modalities,priors,...] [--jobs 6]

Each experiment of ``experiments.EXPERIMENTS`` the chosen studies need (``experiments.STUDIES``) is one
run folder under ``--runs-dir`` trained with all its seeds at once (``runner.train``: the preset's
``num_seeds``, 10 for the default preset and 2 for tiny, or ``--seeds``; run i of N starts from
``jax.random.split(PRNGKey(--seed), N)[i]``, recorded in ``summary.json``); runs
with the same config and hyperparameters (``state_dim_5`` and ``priors_reward``) are trained
once. A finished run (``eval.json`` present) is skipped on a rerun and an interrupted one is
resumed from its last checkpoint (written every 120 s and on SIGINT/SIGTERM). The analysis
(``drivers.analyze.analyze_run``: PCA, correlations, t-SNE, GTC, KNN-MSE, ridge-probe R^2 of every
seed on its own greedy rollouts and on the arena's fixed probe set, lights-off robustness) runs
on the runs whose representation the studies examine, the transfer study
exports a run and checks the exported policy against the trainer's greedy actions, and
``--out`` (default ``reports/``) receives ``REPORT.md``, ``summary.json``, the figures and
each experiment's config (``reproduce_report``): every result as mean and IQM over seeds with
95% stratified-bootstrap intervals beside the per-seed values, and the claims table
(``experiments.CLAIMS`` judged by ``drivers.claims``).

``--jobs N`` trains and analyses N experiments at a time, each in a worker process of its own
(``run_experiment``): on one GPU the latency-bound runs overlap their compiles, host work
and small kernels. SIGINT/SIGTERM (to the driver or to its whole process group) lets the
chunks and analyses in flight finish, checkpoints the interrupted runs, starts nothing more
and records what finished in ``summary.json``; a second signal quits at once (during a
chunk of a run trained in the driver, at the chunk's end). A failed
experiment does not stop the others; the call then exits with 1 and a rerun retries it.

The reproduction can be made in several sittings (e.g. one study group per device call):
a finished run needs only its small files (``eval.json``, ``wall.json``, ``episodes.csv``;
not its checkpoints) to be skipped, and an analysis or transfer check already in
``--out/summary.json`` is kept, not redone, while its run's ``eval.json`` is unchanged (same
preset, seed and analysis episodes). ``summary.json`` keeps the earlier sittings' entries,
so a last call with every study writes the whole report.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import time
import traceback

import numpy as np

from rsprior_jax import rundir
from rsprior_jax.drivers import experiments as X
from rsprior_jax.drivers.reproduce_report import ANALYSED, device_name, unchanged, write_report, write_summary


def _key(cfg, hypers):
    return json.dumps([dataclasses.asdict(cfg), {k: float(v) for k, v in hypers.items()}], sort_keys=True, default=str)


def plan(studies, preset, **overrides) -> tuple[dict, dict]:
    """-> ({experiment: run name}, {run name: (config, hypers, about)}); identical configs share a run."""
    unknown = [s for s in studies if s not in X.STUDIES]
    if unknown:
        raise ValueError(f"unknown stud(y/ies) {', '.join(unknown)}; use some of {', '.join(X.STUDIES)}.")
    # Names are decided over every study in one fixed order, so that a shared config runs under
    # the same name whichever studies a call asks for (sittings then share their runs).
    alias, every, seen = {}, {}, {}
    for study in X.STUDIES:
        for name in X.STUDIES[study]:
            if name in alias:
                continue
            cfg, hyp = X.experiment(name, preset, **overrides)
            k = _key(cfg, hyp)
            if k in seen:
                alias[name] = seen[k]
                continue
            seen[k] = alias[name] = name
            every[name] = (cfg, hyp, X.EXPERIMENTS[name]["about"])
    wanted = [name for study in studies for name in X.STUDIES[study]]
    return {n: alias[n] for n in wanted}, {r: every[r] for r in dict.fromkeys(alias[n] for n in wanted)}


# Runs whose State-Net learns from the TD loss or a reconstruction take longest (BENCHMARKS.md),
# so with several experiments at a time they start first.
_LONGEST_FIRST = ("end_to_end", "autoencoder")

# The stop request of this process; in the workers also the driver's (a shared Event).
_stop = {"requested": False, "event": None, "driver": False}


def _stopping() -> bool:
    return _stop["requested"] or (_stop["event"] is not None and _stop["event"].is_set())


def _request_stop(signum, _frame):
    if _stop["driver"] and _stop["requested"]:
        raise KeyboardInterrupt  # a second signal to the driver quits at once
    _stop["requested"] = True


def _worker_start(event):
    """Each worker process: the driver's stop Event; SIGINT/SIGTERM ask it to stop after the chunk
    or analysis in flight (until here they were ignored, from the driver); the XLA cache on."""
    from rsprior_jax import enable_compile_cache

    _stop["event"] = event
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _request_stop)
    enable_compile_cache()


def run_experiment(job: dict) -> dict:
    """Train one experiment's run (or skip it when finished) and analyse it (or keep the earlier analysis).

    ``job``: name, config, hypers, about, folder, seed, progress, label, analyse (bool),
    dest (the analysis folder), analysis_episodes, prev (the earlier summary). Returns
    {"name", "result": eval.json plus wall_s, or None when stopped, "analysis": dict or None
    (None also when a stop came before it), "worked": whether it trained or analysed}.
    Runs in a worker process or, with one job at a time, in the driver.
    """
    from rsprior_jax.drivers import runner

    name, folder, cfg, hyp = job["name"], job["folder"], job["config"], job["hypers"]
    log = lambda msg: print(f"{job['label']}{msg}", flush=True)
    done = {"name": name, "result": None, "analysis": None, "worked": False}
    if _stopping():
        return done
    wall_file = os.path.join(folder, "wall.json")
    resume = os.path.isfile(os.path.join(folder, "config.json"))
    if os.path.isfile(os.path.join(folder, "eval.json")) and os.path.isfile(wall_file):
        log("done before, skipped")
    else:
        log(f"{job['about']} ({'resuming' if resume else f'{cfg.num_seeds} seeds'})")
        done["worked"] = True
        before = json.load(open(wall_file))["wall_s"] if os.path.isfile(wall_file) else 0.0
        t0 = time.perf_counter()
        summary = runner.train(None if resume else cfg, None if resume else hyp, folder, seed=job["seed"],
                               resume=resume,
                               overwrite=not resume, progress=job["progress"], log=log, keep_checkpoints=1,
                               should_stop=_stopping)
        rundir.atomic_write(wall_file, json.dumps({"wall_s": before + time.perf_counter() - t0}))
        if summary.get("stopped"):
            _stop["requested"] = True  # jobs already queued to this worker do not start
            return done
    with open(os.path.join(folder, "eval.json")) as f:
        done["result"] = json.load(f)
    with open(wall_file) as f:
        done["result"]["wall_s"] = json.load(f)["wall_s"]
    if job["analyse"]:
        prev, dest = job["prev"], job["dest"]
        if unchanged(prev, name, done["result"]) and name in prev.get("analyses", {}) and os.path.isdir(dest):
            log("analysis kept from the earlier report")
            done["analysis"] = prev["analyses"][name]
        elif not _stopping():
            from rsprior_jax.drivers.analyze import analyze_run

            log("analysis")
            done["worked"] = True
            done["analysis"] = analyze_run(folder, episodes=job["analysis_episodes"], out=dest, log=log)
            shutil.copy(os.path.join(folder, "curves.png"), os.path.join(dest, "learning_curves.png"))
    return done


def _check_folders(runs, runs_dir, seed):
    for name, (cfg, hyp, _) in runs.items():
        folder = os.path.join(runs_dir, name)
        if os.path.isfile(os.path.join(folder, "config.json")) and \
                rundir.load_config(folder) != (cfg, {k: float(v) for k, v in hyp.items()}, seed):
            raise ValueError(f"run folder {folder!r} holds another config or seed than experiment {name!r}; "
                             "remove it or use another --runs-dir.")


def _run_all(jobs_list, jobs, progress) -> tuple[dict, dict, dict, bool]:
    """Every job, ``jobs`` at a time (worker processes when more than one).

    -> (results, analyses, failures {name: error}, whether any job trained or analysed). A
    failed job does not stop the others. A stop (``_stopping()``) lets the chunks and analyses
    in flight finish and starts no more jobs.
    """
    from tqdm import tqdm

    results, analyses, failures, worked = {}, {}, {}, []

    def collect(done):
        worked.append(done["worked"])
        if done["result"] is None:  # stopped: no more jobs start
            _stop["requested"] = True
            return
        results[done["name"]] = done["result"]
        if done["analysis"] is not None:
            analyses[done["name"]] = done["analysis"]

    def failed(name, error, trace):
        failures[name] = f"{type(error).__name__}: {error}"
        print(f"{name}: failed: {failures[name]}\n{trace}", file=sys.stderr, flush=True)

    if jobs == 1:
        for job in jobs_list:
            try:
                collect(run_experiment(job))
            except Exception as e:
                failed(job["name"], e, traceback.format_exc())
        return results, analyses, failures, any(worked)
    bar = tqdm(total=len(jobs_list), desc="experiments", unit="exp", disable=not progress, dynamic_ncols=True)
    ctx = mp.get_context("spawn")
    event = ctx.Event()
    # The workers start with SIGINT/SIGTERM ignored (inherited), so that a signal while they
    # boot cannot kill one and break the pool; each then installs its own handler. All of
    # them start during the submits.
    handlers = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        pool = cf.ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_worker_start, initargs=(event,))
        pending = {pool.submit(run_experiment, job): job["name"] for job in jobs_list}
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
    try:
        while pending:
            ready, _ = cf.wait(pending, timeout=0.2, return_when=cf.FIRST_COMPLETED)
            for future in ready:
                name = pending.pop(future)
                bar.update()
                if future.cancelled():
                    continue
                try:
                    collect(future.result())
                except Exception as e:  # the remote traceback is the exception's cause
                    failed(name, e, str(e.__cause__ or ""))
            if _stopping() and not event.is_set():
                event.set()  # reaches every worker: chunks and analyses in flight finish, queued jobs do not start
                for future in pending:
                    future.cancel()
    except KeyboardInterrupt:  # a second signal: quit at once; the runs resume from their last checkpoints
        for child in mp.active_children():
            child.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    return results, analyses, failures, any(worked)


def _transfer(folder, out, log, n=32):
    """Export seed 0 of `folder`, reload it with ``policy.load`` and compare its actions with the trainer's."""
    import jax
    import jax.numpy as jnp

    from rsprior_jax import acting, policy
    from rsprior_jax.drivers import export

    path = os.path.join(out, "policy.npz")
    export.export(folder, path, seed_index=0)
    pol = policy.load(path)
    trainer, runs, config, _, _ = rundir.load_run(folder)
    one = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
    env = trainer.env
    state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(7), n))
    multi = env.num_targets > 1
    q_fn = acting.network_q(trainer, one(runs.s_params), one(runs.q_params))
    q, _ = q_fn(state.obs, state.info["pose"], state.target)
    expected = np.asarray(jnp.argmax(q, -1))

    def act(i):
        return pol.act(np.asarray(state.obs["camera"][i]), np.asarray(state.obs["lidar"][i]),
                       target=np.asarray(state.target[i]) if multi else None, pose=np.asarray(state.info["pose"][i]))

    got = np.array([act(i) for i in range(n)])
    t0 = time.perf_counter()
    for i in range(n):
        act(i)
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


def _drop_checkpoints(args, overrides, log):
    """Delete the checkpoints of finished runs whose analysis (and transfer check), where a study needs one,
    are in summary.json."""
    alias, runs = plan(list(X.STUDIES), args.preset, **overrides)
    with open(os.path.join(args.out, "summary.json")) as f:
        summary = json.load(f)
    analysed = {alias[n] for s in ANALYSED for n in X.STUDIES[s]}
    transfer_run = alias[X.STUDIES["transfer"][0]]
    for name in runs:
        folder = os.path.join(args.runs_dir, name)
        ckpt = os.path.join(folder, "checkpoints")
        if not os.path.isdir(ckpt) or not os.path.isfile(os.path.join(folder, "eval.json")):
            continue
        with open(os.path.join(folder, "eval.json")) as f:
            current = json.load(f)
        if not unchanged(summary, name, current):  # recorded for an earlier version of the run
            continue
        if (name in analysed and name not in summary["analyses"]) or \
                (name == transfer_run and (summary.get("transfer") or {}).get("run") != name):
            continue
        shutil.rmtree(ckpt)
        log(f"{name}: checkpoints deleted (finished, analysed)")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m rsprior_jax.reproduce", description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="default", help="config preset of every experiment: default (GPU) or tiny (CPU)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per experiment (default: the preset's)")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--episodes", type=int, default=None, help="episode budget per run (default: the preset's)")
    p.add_argument("--studies", default=",".join(X.STUDIES),
                   help=f"comma-separated studies (default all: {','.join(X.STUDIES)})")
    p.add_argument("--out", default="reports", help="report folder (default reports)")
    p.add_argument("--runs-dir", default=os.path.join("runs", "reproduce"), help="run folders (default runs/reproduce)")
    p.add_argument("--analysis-episodes", type=int, default=32, help="greedy episodes per seed for the analysis")
    p.add_argument("--jobs", type=int, default=1,
                   help="experiments trained and analysed at a time, each in its own process (default 1; on one GPU "
                        "several overlap their compiles, host work and small kernels)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.add_argument("--drop-checkpoints", action="store_true",
                   help="after the report, delete the checkpoints of finished runs that no study needs any more "
                        "(their analysis and transfer check are in summary.json), for carrying the run folders")
    args = p.parse_args(argv)
    if args.jobs < 1:
        print(f"error: --jobs {args.jobs} is invalid; it must be an integer >= 1.", file=sys.stderr)
        return 2
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    if args.jobs > 1:
        # Set before any JAX backend starts (the workers inherit it): processes sharing a GPU
        # must not each reserve most of its memory.
        os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    log = lambda msg: print(msg, flush=True)
    # One stop request for the whole call: the work in flight finishes and what finished is
    # recorded; a second signal quits at once.
    _stop.update(requested=False, driver=True)
    handlers = {s: signal.signal(s, _request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _reproduce(args, log)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stopped at once; rerun the same command to continue (finished runs are kept in {args.runs_dir}).")
        return 130
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        _stop["driver"] = False


def _reproduce(args, log) -> int:
    from rsprior_jax import enable_compile_cache
    enable_compile_cache()

    studies = [s.strip() for s in args.studies.split(",") if s.strip()]
    overrides = {k: v for k, v in (("num_seeds", args.seeds), ("episodes", args.episodes)) if v is not None}
    alias, runs = plan(studies, args.preset, **overrides)
    _check_folders(runs, args.runs_dir, args.seed)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    prev = _previous(args.out, args)
    analysed = {alias[n] for s in studies if s in ANALYSED for n in X.STUDIES[s]}
    order = sorted(runs, key=lambda name: name not in _LONGEST_FIRST) if args.jobs > 1 else list(runs)
    jobs_list = [{"name": name, "config": runs[name][0], "hypers": runs[name][1], "about": runs[name][2],
                  "folder": os.path.join(args.runs_dir, name), "seed": args.seed,
                  "progress": not args.no_progress and args.jobs == 1, "label": f"[{i}/{len(runs)}] {name}: ",
                  "analyse": name in analysed, "dest": os.path.join(args.out, "analysis", name),
                  "analysis_episodes": args.analysis_episodes, "prev": prev}
                 for i, name in enumerate(order, 1)]
    results, analyses, failures, worked = _run_all(jobs_list, args.jobs, not args.no_progress)
    complete = len(results) == len(runs) and analysed <= set(analyses)
    sitting = {"studies": studies, "jobs": args.jobs, "finished": False, "worked": worked, "device": device_name(),
               "wall_s": time.perf_counter() - t0}
    # What this call finished is recorded at once, before the transfer check, so that a stop
    # from here on loses nothing of it.
    write_summary(args.out, results, analyses, None, alias, args, sitting, prev)
    transfer = None
    if complete and "transfer" in studies and not _stopping():
        name = alias[X.STUDIES["transfer"][0]]
        kept = prev.get("transfer") or {}
        if kept.get("run") == name and unchanged(prev, name, results[name]) and \
                os.path.isfile(os.path.join(args.out, kept["file"])):
            log(f"transfer check of {name}: kept from the earlier report")
            transfer = kept
        else:
            transfer = {**_transfer(os.path.join(args.runs_dir, name), args.out, log), "run": name}
            sitting["worked"] = True
    complete = complete and ("transfer" not in studies or transfer is not None)
    sitting.update(finished=complete, wall_s=time.perf_counter() - t0)
    sittings = write_summary(args.out, results, analyses, transfer, alias, args, sitting, prev)
    if complete:
        write_report(args.out, studies, alias, runs, results, analyses, transfer, args, sittings)
        log(f"report: {os.path.join(args.out, 'REPORT.md')} ({time.perf_counter() - t0:.0f} s)")
    if args.drop_checkpoints:
        _drop_checkpoints(args, overrides, log)
    if not complete and not failures:
        print(f"interrupted with {len(results)}/{len(runs)} experiments done (recorded in "
              f"{os.path.join(args.out, 'summary.json')}); rerun the same command to continue "
              f"(finished runs are kept in {args.runs_dir}).")
    if failures:
        print(f"error: {len(failures)} experiment(s) failed: " + "; ".join(f"{k}: {v}" for k, v in failures.items())
              + f". The others are recorded in {os.path.join(args.out, 'summary.json')}; rerun to retry.",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
