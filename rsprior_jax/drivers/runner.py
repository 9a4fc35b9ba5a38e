"""``train``: a run folder (``rsprior_jax.rundir``) trained by the driver loop (``loop.run_chunks``).

Between chunks it logs (``metrics.csv``, TensorBoard), shows progress, checks that the
losses are finite, checkpoints (orbax, atomic) and reacts to SIGINT/SIGTERM by saving and
stopping. At the end it runs the greedy evaluation and writes the learning curves.
"""

from __future__ import annotations

import json
import os
import threading

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import config as C
from rsprior_jax import rundir
from rsprior_jax.drivers import plots
from rsprior_jax.drivers.ahead import compile_ahead, runs_shapes
from rsprior_jax.drivers.loop import StopSignals, budget_reached, run_chunks
from rsprior_jax.drivers.memory import check_fits
from rsprior_jax.keys import host_keys
from rsprior_jax.rundir import LOSS_COLUMNS, METRIC_COLUMNS, TIMING_COLUMNS, TrainingError, atomic_write, csv_text
from rsprior_jax.schedule import chunk_limit
from rsprior_jax.train import DIAGNOSTICS, PRIOR_TERMS, init_args, make_train

__all__ = ["train", "TrainingError", "METRIC_COLUMNS", "TIMING_COLUMNS"]


def _row(chunk, runs, m, num_envs) -> dict:
    """One ``metrics.csv`` row {column: value} from a chunk's metrics (pooled over runs)."""
    m = jax.tree_util.tree_map(np.asarray, m)
    done = m["episodes_done"].sum()
    safe = lambda x: float(x / done) if done else float("nan")
    row = {"chunk": chunk, "env_steps": int(np.asarray(runs.env_steps).max()) * num_envs,
           "episodes": float(np.asarray(runs.episodes).mean()), "mean_return": safe(m["return_sum"].sum()),
           "success_rate": safe(m["reached_sum"].sum()), "crash_ratio": safe(m["crashed_sum"].sum()),
           "td_loss": float(m["td_loss_sum"].sum() / max(m["td_updates"].sum(), 1))}
    row.update({column: float(m["prior_terms"][term].mean()) for column, term in zip(LOSS_COLUMNS[1:], PRIOR_TERMS)})
    row["state_updates"] = float(np.asarray(runs.state_updates).mean())
    for name in DIAGNOSTICS:  # mean over the seeds that have had a State-Net update; NaN before any has
        values = np.asarray(m["diagnostics"][name], float)
        row[name] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
    return row


@jax.jit
def _all_finite(q_params, s_params):
    """(Q-Net, State-Net) parameters all finite: one program for every leaf (a check per leaf compiled one each)."""
    return tuple(jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))
                 for tree in (q_params, s_params))


def _eval_key(seed):
    return host_keys(lambda: jax.random.PRNGKey(seed + 1))


def _check_finite(chunk, m, runs):
    m = jax.tree_util.tree_map(np.asarray, m)
    if not np.all(np.isfinite(m["td_loss_sum"])):
        return f"the TD loss became non-finite in chunk {chunk}"
    for k, v in m["prior_terms"].items():
        if not np.all(np.isfinite(v)):
            return f"the prior loss term {k!r} became non-finite in chunk {chunk}"
    for name, finite in zip(("q_params", "s_params"), _all_finite(runs.q_params, runs.s_params)):
        if not bool(finite):
            return f"parameters {name} became non-finite in chunk {chunk}"
    return None


def train(config: C.TrainConfig | None, hypers: dict | None, out: str, seed: int = 0, resume: bool = False,
          overwrite: bool = False, progress: bool = True, checkpoint_every_s: float = 120.0,
          max_chunks: int | None = None, log=print, keep_checkpoints: int = 2, should_stop=None) -> dict:
    """Train ``config.num_seeds`` runs into folder `out`; returns the final summary.

    Everything is checked before the folder is touched: the folder (``rundir.check_folder``),
    the arena and config (``make_train``), the device memory of the state (``memory.check_fits``)
    and, to resume, the folder's files; bad input raises ValueError, a refused folder
    TrainingError. ``overwrite`` deletes a run folder only after those checks, and a start that
    fails or is stopped before the first chunk removes what it made.

    SIGINT/SIGTERM are a stop request from the start (compiling included): after the chunk in
    flight the runs are checkpointed and this returns ``{"stopped": True, ...}``; before the first
    chunk nothing is trained and it returns at once (the process then exits when the chunk's and the
    evaluation's compiles in flight end, ``drivers/ahead.py``). A second signal exits the process at once.
    ``max_chunks`` stops early (after saving a checkpoint), as an interruption would; so does
    ``should_stop()`` returning True after a chunk (a caller's own stop request, e.g. a signal
    that came before this function took over SIGINT/SIGTERM).
    ``keep_checkpoints`` is how many checkpoints stay on disk. Each holds the replay, except the last one of a
    finished run, a stop after the chunk that spent the budget included: a finished run trains no more and no reader
    of it (analysis, export, the reproduction) uses its replay, so that checkpoint is saved without it
    (``replay=None``: 6 GB less to copy from the device and write for 10 runs of the default preset), and
    ``rundir.restore_checkpoint`` gives its runs the empty replay ``buffer.init`` makes.
    """
    with StopSignals() as stop:
        return _train(config, hypers, out, seed, resume, overwrite, progress, checkpoint_every_s, max_chunks, log,
                      keep_checkpoints, should_stop, stop)


def _start(config, hypers, out, seed, resume, overwrite, stop, log):
    """Check everything, then make the folder and the runs -> (config, hypers, seed, trainer, runs, rows, timing,
    start, ahead), or None if a stop came first. Nothing is written or deleted before every check has passed.
    `ahead`: the chunk, ``init`` and the evaluation, compiling in threads of their own while the probe set is made
    here."""
    import orbax.checkpoint as ocp

    rundir.check_folder(out, resume, overwrite)
    if resume:
        config, hypers, seed = rundir.load_config(out)
    trainer = make_train(config)  # the arena (path, MJCF, sites) and the env options are checked here
    args = init_args(config, hypers, seed)
    shapes = runs_shapes(trainer, args)  # read from init's kept program on a warm start: no trace
    check_fits(trainer, shapes=shapes)
    ckpt_dir = os.path.abspath(os.path.join(out, "checkpoints"))
    rows, timing, start = [], [], 0
    reader = None
    if resume and os.path.isdir(ckpt_dir):
        reader = ocp.CheckpointManager(ckpt_dir, options=ocp.CheckpointManagerOptions(create=False))
        start = reader.latest_step() or 0
    if start:
        metrics_csv, timing_csv = os.path.join(out, "metrics.csv"), os.path.join(out, "timing.csv")
        rows = rundir.read_metric_rows(metrics_csv, upto=start)
        timing = rundir.read_rows(timing_csv, upto=start) if os.path.isfile(timing_csv) else []
    if stop():
        log(f"stopped before training began (signal {stop.signal}); nothing was written.")
        return None
    made = None if resume else rundir.prepare_folder(out, False, overwrite)

    def undo():  # a new run's folder as it was before: absent, or empty
        if made is not None:
            import shutil
            shutil.rmtree(out, ignore_errors=True)
            if not made:
                os.makedirs(out, exist_ok=True)

    try:
        if not resume:
            rundir.save_config(out, config, hypers, seed)
        ahead = compile_ahead(trainer, args, _eval_key(seed), runs=shapes)
        trainer.chunk.ready()  # the probe set explored while the chunk compiles (it compiles from its shapes)
        runs = ahead.init.get()(*args)
        if start:
            abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, runs)
            runs = rundir.restore_checkpoint(reader, start, abstract, ckpt_dir)
    except BaseException:
        undo()
        raise
    if stop():
        undo()
        log(f"stopped before training began (signal {stop.signal}); "
            + ("the folder is as it was." if resume else "nothing was trained and the folder is removed."))
        return None
    if start:
        log(f"resumed {out} at chunk {start} ({int(np.asarray(runs.episodes).min())} episodes)")
    return config, hypers, seed, trainer, runs, rows, timing, start, ahead


def _train(config, hypers, out, seed, resume, overwrite, progress, checkpoint_every_s, max_chunks, log,
           keep_checkpoints, should_stop, stop):
    import orbax.checkpoint as ocp
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    started = _start(config, hypers, out, seed, resume, overwrite, stop, log)
    if started is None:
        return {"stopped": True, "chunk": 0}
    config, hypers, seed, trainer, runs, rows, timing, start, ahead = started
    ckpt_dir = os.path.abspath(os.path.join(out, "checkpoints"))
    manager = ocp.CheckpointManager(ckpt_dir, options=ocp.CheckpointManagerOptions(max_to_keep=keep_checkpoints,
                                                                                    create=True))
    metrics_csv, timing_csv = os.path.join(out, "metrics.csv"), os.path.join(out, "timing.csv")

    def requested():  # the caller's stop request (always asked) or a signal
        asked = bool(should_stop()) if should_stop is not None else False
        return asked or stop()

    steps_per_chunk = config.chunk_steps * config.num_envs * config.num_seeds
    writer = SummaryWriter(os.path.join(out, "tb"))
    bar = tqdm(total=config.episodes, initial=int(np.asarray(runs.episodes).min()), desc=f"{config.env} episodes",
               disable=not progress, unit="ep", dynamic_ncols=True)

    def save(step, runs, wait=True):
        if step in manager.all_steps():  # already saved (a timed save on the last chunk, or a resumed finished run)
            return
        manager.save(step, args=ocp.args.StandardSave(runs), force=True)  # the arrays are read before it returns
        if wait:
            manager.wait_until_finished()

    preload = threading.Thread(target=plots.preload, name="report imports", daemon=True)

    def on_chunk(chunk, runs, m, seconds):
        if preload.ident is None:  # not started yet
            # rliable and matplotlib, which only the end of a finished run needs, are imported while the device
            # trains (after the first chunk, when every program is traced: the tracing threads need the GIL before).
            preload.start()
        fault = _check_finite(chunk, m, runs)
        if fault:
            atomic_write(metrics_csv, csv_text(METRIC_COLUMNS, rows))
            raise TrainingError(f"{fault}; stopped. The last good checkpoint is kept in {ckpt_dir}.")
        row = _row(chunk, runs, m, config.num_envs)
        rows.append([row[c] for c in METRIC_COLUMNS])
        timing.append([chunk, row["env_steps"], seconds, steps_per_chunk / seconds])
        for name in METRIC_COLUMNS[1:]:
            value = row[name]
            if value == value:
                group = "losses" if name in LOSS_COLUMNS else "diagnostics" if name in DIAGNOSTICS else "charts"
                writer.add_scalar(f"{group}/{name}", value, row["env_steps"])
        atomic_write(metrics_csv, csv_text(METRIC_COLUMNS, rows))
        atomic_write(timing_csv, csv_text(TIMING_COLUMNS, timing))
        writer.add_scalar("charts/env_steps_per_s", steps_per_chunk / seconds, row["env_steps"])
        bar.n = int(np.asarray(runs.episodes).min())
        bar.set_postfix(success=f"{row['success_rate']:.2f}", crash=f"{row['crash_ratio']:.2f}",
                        sps=f"{steps_per_chunk / seconds:.0f}")
        bar.refresh()

    finished = budget_reached(config.episodes)

    def checkpoint(step, runs):  # the loop's saves; a stop after the chunk that spent the budget leaves the replay out
        save(step, runs.replace(replay=None) if finished(runs) else runs)

    try:
        chunk_fn = lambda r: ahead.chunk.get()(r)  # noqa: E731  (waits for its compile at the first chunk only)
        result = run_chunks(chunk_fn, runs, on_chunk, requested, done=finished,
                            limit=chunk_limit(config, trainer.env.config.max_steps), start=start,
                            max_chunks=max_chunks, checkpoint=checkpoint,
                            checkpoint_every_s=checkpoint_every_s, signals=False)  # ``stop`` has them
    finally:
        bar.close()
        writer.close()
    runs, chunk = result.runs, result.chunk

    log_arrays, n = rundir.episode_log(runs)
    episodes_csv = csv_text(rundir.EPISODE_COLUMNS, rundir.episodes_table(log_arrays, n))
    atomic_write(os.path.join(out, "episodes.csv"), episodes_csv)
    if result.stopped is not None:
        why = "chunk limit" if result.stopped == "max_chunks" else \
            f"signal {stop.signal}" if stop.signal is not None else "stop request"
        log(f"stopped at chunk {chunk} ({why}); continue with --resume {out}")
        return {"stopped": True, "chunk": chunk}
    # Finished: the replay is needed no more (see ``train``), and the last checkpoint, the runs without it, is written
    # in orbax's thread while the evaluation, the aggregates and the curves are made; eval.json, which marks a finished
    # run, is written once the checkpoint is complete. The evaluation is dispatched first (it reads the networks
    # alone), so the host makes the episode log's statistics and the curves while the device plays its episodes.
    log(f"final evaluation: {config.eval_episodes} greedy episodes per run; seed statistics, learning curves")
    evaluation = ahead.evaluate.get()(runs, _eval_key(seed))
    save(chunk, runs.replace(replay=None), wait=False)
    try:
        summary = rundir.summarize_log(log_arrays, n)
        on_log = [k for k in rundir.AGGREGATED if k in summary]
        aggregates = rundir.seed_aggregates(summary, keys=on_log)  # mean, IQM, 95% CI over seeds; per-seed kept
        plots.learning_curves(log_arrays, n, os.path.join(out, "curves.png"),
                              title=f"{config.env} ({config.representation})")
        ev = jax.tree_util.tree_map(lambda x: np.asarray(x).tolist(), evaluation)
        summary.update(ev)
        summary["eval_success_mean"] = float(np.mean(ev["eval_success"]))
        summary["eval_crash_mean"] = float(np.mean(ev["eval_crash"]))
        aggregates.update(rundir.seed_aggregates(summary, keys=[k for k in rundir.AGGREGATED if k not in on_log]))
        summary["aggregates"] = {k: aggregates[k] for k in rundir.AGGREGATED}
    finally:
        manager.wait_until_finished()
    atomic_write(os.path.join(out, "eval.json"), json.dumps(summary, indent=2))
    return summary
