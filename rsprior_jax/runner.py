"""The driver: a Python loop over compiled training chunks, with a run folder.

Between chunks it logs (``metrics.csv``, TensorBoard), shows progress, checks that the
losses are finite, checkpoints (orbax, atomic) and reacts to SIGINT/SIGTERM by saving and
stopping. At the end it runs the greedy evaluation and writes the learning curves.

Run folder::

    config.json      static config, hyperparameters, seed, versions
    metrics.csv      one row per chunk (pooled over seeds); deterministic for a seed
    timing.csv       wall time and env-steps/s per chunk
    episodes.csv     one row per (seed, episode)
    eval.json        final greedy evaluation per seed
    curves.png       success rate and crash ratio (rolling 100 episodes), mean +- std over seeds
    tb/              TensorBoard events
    checkpoints/     orbax checkpoints of the full training state (replay included)
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import signal
import time

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import config as C
from rsprior_jax.train import LOG_FIELDS, make_train

METRIC_COLUMNS = ("chunk", "env_steps", "episodes", "mean_return", "success_rate", "crash_ratio",
                  "td_loss", "temporal_coherence", "proportionality", "causality", "repeatability",
                  "regularisation", "prior_total", "state_updates")
# Wall-clock figures differ between identical runs, so they live apart from metrics.csv.
TIMING_COLUMNS = ("chunk", "env_steps", "seconds", "env_steps_per_s")


class TrainingError(RuntimeError):
    """A run stopped for a reason the user must see (non-finite loss, bad folder...)."""


def _atomic_write(path, text):
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _csv_text(columns, rows):
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(columns)
    w.writerows(rows)
    return buf.getvalue()


def _prepare_folder(out, resume, overwrite):
    if resume:
        if not os.path.isfile(os.path.join(out, "config.json")):
            raise TrainingError(f"cannot resume {out!r}: it holds no config.json of a run.")
        return
    if os.path.exists(out) and os.listdir(out):
        if not overwrite:
            raise TrainingError(f"run folder {out!r} is not empty; pass --resume to continue it or --overwrite to replace it.")
        import shutil
        shutil.rmtree(out)
    try:
        os.makedirs(out, exist_ok=True)
        probe = os.path.join(out, ".write_test")
        open(probe, "w").close()
        os.remove(probe)
    except OSError as e:
        raise TrainingError(f"run folder {out!r} is not writable: {e.strerror}.") from None


def save_config(out, config, hypers, seed):
    import mujoco
    payload = {"config": dataclasses.asdict(config), "hypers": {k: float(v) for k, v in hypers.items()},
               "seed": seed, "versions": {"jax": jax.__version__, "mujoco": mujoco.__version__}}
    _atomic_write(os.path.join(out, "config.json"), json.dumps(payload, indent=2))


def load_config(out):
    with open(os.path.join(out, "config.json")) as f:
        payload = json.load(f)
    cfg = payload["config"]
    cfg["env_overrides"] = tuple(tuple(kv) if not isinstance(kv[1], list) else (kv[0], tuple(map(tuple, kv[1])))
                                 for kv in cfg["env_overrides"])
    cfg["q_hidden"] = tuple(cfg["q_hidden"])
    return C.TrainConfig(**cfg), payload["hypers"], payload["seed"]


def _row(chunk, runs, m, num_envs):
    m = jax.tree_util.tree_map(np.asarray, m)
    done = m["episodes_done"].sum()
    safe = lambda x: float(x / done) if done else float("nan")
    terms = m["prior_terms"]
    return [chunk, int(np.asarray(runs.env_steps).max()) * num_envs, float(np.asarray(runs.episodes).mean()),
            safe(m["return_sum"].sum()), safe(m["reached_sum"].sum()), safe(m["crashed_sum"].sum()),
            float(m["td_loss_sum"].sum() / max(m["td_updates"].sum(), 1)),
            *(float(terms[k].mean()) for k in ("temporal_coherence", "proportionality", "causality",
                                               "repeatability", "regularisation", "total")),
            float(np.asarray(runs.state_updates).mean())]


def _check_finite(chunk, m, runs):
    m = jax.tree_util.tree_map(np.asarray, m)
    if not np.all(np.isfinite(m["td_loss_sum"])):
        return f"the TD loss became non-finite in chunk {chunk}"
    for k, v in m["prior_terms"].items():
        if not np.all(np.isfinite(v)):
            return f"the prior loss term {k!r} became non-finite in chunk {chunk}"
    for name in ("q_params", "s_params"):
        leaves = jax.tree_util.tree_leaves(getattr(runs, name))
        if not all(bool(jnp.all(jnp.isfinite(x))) for x in leaves):
            return f"parameters {name} became non-finite in chunk {chunk}"
    return None


def _episodes_table(runs):
    log = {f: np.asarray(runs.episode_log[f]) for f in LOG_FIELDS}
    n = np.asarray(runs.episodes)
    rows = []
    for seed in range(log["return"].shape[0]):
        for e in range(int(n[seed])):
            rows.append([seed, e, *(log[f][seed, e].item() for f in LOG_FIELDS)])
    return rows


def chunk_limit(config: C.TrainConfig, max_steps: int) -> int:
    """Chunks that always suffice for the episode budget: episodes end by the step limit at the latest."""
    return math.ceil(config.episodes / config.num_envs * max_steps / config.chunk_steps) + 1


def init_args(config, hypers: dict, seed: int) -> tuple:
    """``trainer.init``'s arguments: one key per run from ``seed``, the hyperparameters broadcast to the runs."""
    R = config.num_seeds
    return jax.random.split(jax.random.PRNGKey(seed), R), {k: jnp.broadcast_to(jnp.float32(v), (R,)) for k, v in hypers.items()}


def train(config: C.TrainConfig | None, hypers: dict | None, out: str, seed: int = 0, resume: bool = False,
          overwrite: bool = False, progress: bool = True, checkpoint_every_s: float = 120.0, max_chunks: int | None = None,
          log=print, keep_checkpoints: int = 2, should_stop=None) -> dict:
    """Train ``config.num_seeds`` runs into folder `out`; returns the final summary.

    ``max_chunks`` stops early (after saving a checkpoint), as an interruption would; so does
    ``should_stop()`` returning True after a chunk (a caller's own stop request, e.g. a signal
    that came before this function took over SIGINT/SIGTERM).
    ``keep_checkpoints`` is how many checkpoints stay on disk (each holds the replay).
    """
    import orbax.checkpoint as ocp
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    _prepare_folder(out, resume, overwrite)
    if resume:
        config, hypers, seed = load_config(out)
    else:
        save_config(out, config, hypers, seed)
    trainer = make_train(config)
    runs = trainer.init(*init_args(config, hypers, seed))
    ckpt_dir = os.path.abspath(os.path.join(out, "checkpoints"))
    manager = ocp.CheckpointManager(ckpt_dir, options=ocp.CheckpointManagerOptions(max_to_keep=keep_checkpoints, create=True))
    rows, timing, chunk = [], [], 0
    if resume and manager.latest_step() is not None:
        chunk = manager.latest_step()
        abstract = jax.tree_util.tree_map(ocp.utils.to_shape_dtype_struct, runs)
        runs = manager.restore(chunk, args=ocp.args.StandardRestore(abstract))
        with open(os.path.join(out, "metrics.csv")) as f:
            rows = [r for r in list(csv.reader(f))[1:] if int(r[0]) <= chunk]
        if os.path.isfile(os.path.join(out, "timing.csv")):
            with open(os.path.join(out, "timing.csv")) as f:
                timing = [r for r in list(csv.reader(f))[1:] if int(r[0]) <= chunk]
        log(f"resumed {out} at chunk {chunk} ({int(np.asarray(runs.episodes).min())} episodes)")

    steps_per_chunk = config.chunk_steps * config.num_envs * config.num_seeds
    limit = chunk_limit(config, trainer.env.config.max_steps)
    stop = {"signal": None}
    handlers = {}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        handlers[s] = signal.signal(s, on_signal)
    writer = SummaryWriter(os.path.join(out, "tb"))
    bar = tqdm(total=config.episodes, initial=int(np.asarray(runs.episodes).min()), desc=f"{config.env} episodes",
               disable=not progress, unit="ep", dynamic_ncols=True)

    def save(step):
        if step in manager.all_steps():  # already saved (a timed save on the last chunk, or a resumed finished run)
            return
        manager.save(step, args=ocp.args.StandardSave(runs), force=True)
        manager.wait_until_finished()

    stopped = None
    last_save = time.perf_counter()
    try:
        while int(np.asarray(runs.episodes).min()) < config.episodes and chunk < limit:
            t0 = time.perf_counter()
            runs, m = trainer.chunk(runs)
            jax.block_until_ready(m)
            dt = time.perf_counter() - t0
            chunk += 1
            fault = _check_finite(chunk, m, runs)
            if fault:
                _atomic_write(os.path.join(out, "metrics.csv"), _csv_text(METRIC_COLUMNS, rows))
                raise TrainingError(f"{fault}; stopped. The last good checkpoint is kept in {ckpt_dir}.")
            row = _row(chunk, runs, m, config.num_envs)
            rows.append(row)
            timing.append([chunk, row[1], dt, steps_per_chunk / dt])
            for name, value in zip(METRIC_COLUMNS[1:], row[1:]):
                ns = "losses" if name in ("td_loss", "temporal_coherence", "proportionality", "causality",
                                          "repeatability", "regularisation", "prior_total") else "charts"
                if value == value:
                    writer.add_scalar(f"{ns}/{name}", value, row[1])
            _atomic_write(os.path.join(out, "metrics.csv"), _csv_text(METRIC_COLUMNS, rows))
            _atomic_write(os.path.join(out, "timing.csv"), _csv_text(TIMING_COLUMNS, timing))
            writer.add_scalar("charts/env_steps_per_s", steps_per_chunk / dt, row[1])
            bar.n = int(np.asarray(runs.episodes).min())
            bar.set_postfix(success=f"{row[4]:.2f}", crash=f"{row[5]:.2f}", sps=f"{steps_per_chunk / dt:.0f}")
            bar.refresh()
            if time.perf_counter() - last_save > checkpoint_every_s:
                save(chunk)
                last_save = time.perf_counter()
            if should_stop is not None and should_stop():
                stop["signal"] = stop["signal"] or "request"
            if stop["signal"] is not None or (max_chunks is not None and chunk >= max_chunks):
                stopped = stop["signal"] or "max_chunks"
                save(chunk)
                break
    finally:
        bar.close()
        writer.close()
        for s, h in handlers.items():
            signal.signal(s, h)

    _atomic_write(os.path.join(out, "episodes.csv"), _csv_text(("seed", "episode", *LOG_FIELDS), _episodes_table(runs)))
    if stopped is not None:
        why = {"max_chunks": "chunk limit", "request": "stop request"}.get(stopped, f"signal {stopped}")
        log(f"stopped at chunk {chunk} ({why}); "
            f"continue with --resume {out}")
        return {"stopped": True, "chunk": chunk}
    save(chunk)
    ev = jax.tree_util.tree_map(lambda x: np.asarray(x).tolist(), trainer.evaluate(runs, jax.random.PRNGKey(seed + 1)))
    summary = summarize(runs, config)
    summary.update({k: v for k, v in ev.items()})
    summary["eval_success_mean"] = float(np.mean(ev["eval_success"]))
    summary["eval_crash_mean"] = float(np.mean(ev["eval_crash"]))
    _atomic_write(os.path.join(out, "eval.json"), json.dumps(summary, indent=2))
    from rsprior_jax.plots import learning_curves
    learning_curves(os.path.join(out, "episodes.csv"), os.path.join(out, "curves.png"), title=f"{config.env} ({config.representation})")
    return summary


def summarize(runs, config, window=100):
    """Success rate, crash ratio and return over each seed's last `window` episodes."""
    return summarize_log({f: np.asarray(runs.episode_log[f]) for f in LOG_FIELDS}, np.asarray(runs.episodes), window)


def summarize_log(log, n, window=100):
    """The same from host arrays: episode log {field: [R, budget]} and completed episodes [R].

    Per run: ``last_success``, ``last_crash``, ``last_return`` over the last `window` episodes
    and ``return_auc``, the mean return over all of them (the area under the return curve per
    episode); NaN for a run without episodes. Plus each one's ``_mean`` and ``_std`` over runs.
    """
    n = np.asarray(n)
    out = {"episodes": n.tolist(), "last_success": [], "last_crash": [], "last_return": [], "return_auc": []}
    for s in range(len(n)):
        k = int(n[s])
        last = slice(max(0, k - window), k)
        mean = lambda x: float(x.mean()) if k else float("nan")
        out["last_success"].append(mean(log["reached"][s, last]))
        out["last_crash"].append(mean(log["crashed"][s, last]))
        out["last_return"].append(mean(log["return"][s, last]))
        out["return_auc"].append(mean(log["return"][s, :k]))
    for key in ("last_success", "last_crash", "last_return", "return_auc"):
        out[key + "_mean"] = float(np.mean(out[key]))
        out[key + "_std"] = float(np.std(out[key]))
    return out


def load_run(out: str, step: int | None = None):
    """A trained run folder -> (trainer, runs, config, hypers, seed), restored from its checkpoint.

    ``step`` picks a checkpoint (default: the latest). ``runs`` has the leading run (seed) axis.
    """
    import orbax.checkpoint as ocp

    if not os.path.isfile(os.path.join(out, "config.json")):
        raise ValueError(f"{out!r} is not a run folder: it holds no config.json.")
    config, hypers, seed = load_config(out)
    trainer = make_train(config)
    abstract = jax.eval_shape(trainer.init, *init_args(config, hypers, seed))
    manager = ocp.CheckpointManager(os.path.abspath(os.path.join(out, "checkpoints")))
    step = manager.latest_step() if step is None else step
    if step is None:
        raise ValueError(f"run folder {out!r} holds no checkpoint yet.")
    runs = manager.restore(step, args=ocp.args.StandardRestore(abstract))
    return trainer, runs, config, hypers, seed
