"""Grid search over dynamic hyperparameters (the prior-loss weights, or any of ``DEFAULT_HYPERS``).

    python -m rsprior_jax.sweep --env env1 --preset tiny --seeds 3 --out DIR \\
        --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3'

or over named points (arms), each the base hyperparameters with its own overrides::

    python -m rsprior_jax.sweep --env env1 --seeds 8 --out DIR \\
        --point base --point quantile dynamics_pair_frac=0.1 causality_pair_frac=0.3 \\
        --point paper_schedule max_state_updates=2

``--point NAME [k=v ...]`` (repeated) and ``--grid`` exclude each other: a sweep is either the
Cartesian product of the grid's axes or the list of points given. A point without k=v is the base
hyperparameters (``--preset``'s, with ``--hyper``). Names: letters, digits, ``_ - . +``; a
repeated name, a repeated key in a point, an unknown hyperparameter, a bad value or two points
with the same hyperparameters fail with one sentence (exit 2) before the folder is touched.
Points set dynamic hyperparameters only, so all of them share one compiled program.

Every (point, seed) is one run of the training program. The runs are trained as one compiled program: the
hyperparameters are dynamic arguments with a leading run axis, so a chunk of runs is one ``vmap`` and the sweep never
recompiles. Runs are split into chunks that fit device memory (size from the state's exact byte count, overridable),
and each chunk's run axis is sharded over all devices (``shard_map`` over a 1-D ``Mesh``; every device trains its own
runs, no communication). Several hosts join through ``jax.distributed`` (``--distributed``; the usual coordinator
environment variables).

Run r is point ``r // seeds`` with seed ``r % seeds``; its key depends on the seed index only
(``fold_in(PRNGKey(base_seed), seed)``), so the points of one seed share initialisation and exploration noise (a
paired comparison), and a run's results do not depend on the chunk it landed in or the number of devices.

Sweep folder::

    sweep.json        the arguments (a rerun must match them; then finished runs are skipped, and a
                      rerun with every run finished only writes the report files below again)
    runs/run_NNNNN.json   one file per finished run (written atomically when its chunk ends): point
                      (index), point_name, seed, hypers, the outcome (success_rate, crash_ratio, ...),
                      state_updates, diagnostics (the last State-Net update's, ``train.DIAGNOSTICS``;
                      null before the first), success_curve / crash_curve (per CURVE_WINDOW episodes),
                      probe_scores (the final probe R^2, representations without State-Net updates)
    inflight/         orbax checkpoint of the chunk in flight, written on SIGINT/SIGTERM (a stop after the
                      step that spent its runs' budget writes their files instead)
    inflight.json     which runs (and chunk size) that checkpoint holds
    timeline/runs_NNNNN.json   per chunk of runs (its first run's number): each compiled training chunk's
                      seconds and the State-Net updates it held, of the last time the chunk trained (from
                      ``start_chunk``, its resumed chunk step; ``stopped`` if a stop ended it)
    results.csv       one row per (point, seed), diagnostics columns included  (written by sweep_report)
    points.csv        one row per point: aggregates over seeds with 95% bootstrap intervals
    summary.md        points ranked by mean success (mean, IQM, CI, std, worst seed, crash, heading probe R^2)
    heatmap.png       grid: mean success over two grid axes (other axes averaged); points: points.png instead
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import sys
import threading
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.bound_jit import BoundJit
from rsprior_jax.drivers import plots
from rsprior_jax.drivers.ahead import chunk_ahead, trainer_identity
from rsprior_jax.drivers.loop import StopSignals, UpdateTimeline, budget_reached, run_chunks
from rsprior_jax.drivers.measure import run_budget_env_steps
from rsprior_jax.drivers.memory import auto_chunk_size, one_run, tree_bytes
from rsprior_jax.drivers.sweep_grid import grid_points, parse_grid, parse_points, point_label
from rsprior_jax.drivers.sweep_report import run_results, write_report
from rsprior_jax.keys import host_keys
from rsprior_jax.rundir import RunFolderError, TrainingError, atomic_write, restore_checkpoint
from rsprior_jax.schedule import chunk_limit
from rsprior_jax.train import DIAGNOSTICS, LOG_FIELDS, make_train


@dataclasses.dataclass
class Sweep:
    """A planned sweep: static config, base hyperparameters, the grid or the named points, the seed count."""

    config: C.TrainConfig
    base_hypers: dict
    grid: dict
    seeds: int
    base_seed: int = 0
    named: list | None = None  # [(name, {hyperparameter: value})] (``parse_points``); None: the grid's points

    @property
    def points(self) -> list[dict]:
        """Each point's overrides of the base hyperparameters."""
        return [dict(over) for _, over in self.named] if self.named is not None else grid_points(self.grid)

    @property
    def point_names(self) -> list[str]:
        return [name for name, _ in self.named] if self.named is not None else [point_label(p) for p in self.points]

    @property
    def axes(self) -> list[str]:
        """The hyperparameters the points set (results.csv columns): the grid's axes, or every one a point sets."""
        if self.named is None:
            return list(self.grid)
        return list(dict.fromkeys(k for _, over in self.named for k in over))

    @property
    def num_runs(self):
        return len(self.points) * self.seeds

    def run_hypers(self, r):
        return {**{k: float(v) for k, v in self.base_hypers.items()}, **self.points[r // self.seeds]}

    def manifest(self, chunk_size):
        out = {"config": dataclasses.asdict(self.config),
               "base_hypers": {k: float(v) for k, v in self.base_hypers.items()},
               "grid": self.grid, "seeds": self.seeds, "base_seed": self.base_seed, "chunk_size": chunk_size}
        if self.named is not None:  # absent for a grid: the manifests of grid sweeps stay as they were
            out["points"] = [[name, over] for name, over in self.named]
        return out

    def init_args(self, members: list[int]) -> tuple:
        """``Trainer.init``'s arguments for runs `members` (host arrays): run r's key depends on its seed only
        (``fold_in(PRNGKey(base_seed), seed)``, each seed's made once, on the CPU: ``keys.host_keys``)."""
        base = self.base_seed
        by_seed = host_keys(lambda: [jax.random.fold_in(jax.random.PRNGKey(base), s) for s in range(self.seeds)])
        keys = by_seed[[r % self.seeds for r in members]]
        hyp = {k: np.array([self.run_hypers(r)[k] for r in members], np.float32) for k in C.DEFAULT_HYPERS}
        return keys, hyp


def with_defaults(manifest: dict) -> dict:
    """A stored sweep.json with the config fields and hyperparameters it predates filled by today's defaults
    (they did not exist when it was written, and every new option is off at its default; a field whose default
    changed since takes the value it ran with, ``C.PREDATED_FIELDS``)."""
    fields = {f.name: f.default for f in dataclasses.fields(C.TrainConfig) if f.default is not dataclasses.MISSING}
    fields.update(C.PREDATED_FIELDS)  # fields whose default changed since: the value the sweep ran with
    base = json.loads(json.dumps({"config": {k: v for k, v in fields.items() if k not in manifest["config"]},
                                  "base_hypers": {k: float(v) for k, v in C.DEFAULT_HYPERS.items()}}))
    return {**manifest, "config": {**base["config"], **manifest["config"]},
            "base_hypers": {**base["base_hypers"], **manifest["base_hypers"]}}


def _mesh():
    return Mesh(np.array(jax.devices()), ("runs",))


def _global(mesh, array):
    """A host array -> a global array sharded on its leading (run) axis (works on several hosts)."""
    sharding = NamedSharding(mesh, P("runs"))
    return jax.make_array_from_callback(array.shape, sharding, lambda idx: array[idx])


def _all_hosts_any(flag: bool) -> bool:
    """True if `flag` is set on any process (so every process takes the same branch)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return bool(np.asarray(multihost_utils.process_allgather(np.array(flag))).any())
    return flag


def _to_host(x):
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def _compiled(trainer, mesh):
    spec = P("runs")
    init = jax.jit(jax.shard_map(trainer.init, mesh=mesh, in_specs=(spec, spec), out_specs=spec, check_vma=False))
    # the probe set, bound to the chunk (``bound_jit``): every device holds all of it
    chunk = jax.jit(jax.shard_map(trainer.chunk.fn, mesh=mesh, in_specs=(spec, P()), out_specs=(spec, spec),
                                  check_vma=False), donate_argnums=0)
    return init, BoundJit(chunk, trainer.chunk.consts.placed(NamedSharding(mesh, P())))


def json_safe(value):
    """`value` with every non-finite float as None (JSON has no NaN), through dicts and lists."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def run_sweep(sweep: Sweep, out: str, chunk_size: int | None = None, overwrite: bool = False, progress: bool = True,
              max_chunks: int | None = None, log=lambda msg: print(msg, flush=True)) -> list[dict]:
    """Train every run of `sweep` into folder `out` (resuming what is there); returns results.csv rows.

    ``max_chunks`` stops after that many chunks of this call, as an interruption would.
    """
    import orbax.checkpoint as ocp
    from tqdm import tqdm

    mesh = _mesh()
    D = mesh.size
    lead = jax.process_index() == 0
    total = sweep.num_runs
    manifest_path = os.path.join(out, "sweep.json")
    from rsprior_jax.envs import make
    make(sweep.config.env, **dict(sweep.config.env_overrides))  # the arena's MJCF checked before the folder is touched
    one = functools.cache(lambda: one_run(sweep.config))  # traced once: the memory estimate and the chunk's shapes
    if os.path.exists(out) and not os.path.isdir(out):
        raise TrainingError(f"{out!r} is a file, not a folder; give --out a folder path.")
    if os.path.isfile(manifest_path) and not overwrite:
        with open(manifest_path) as f:
            old = json.load(f)
        if chunk_size is None:
            chunk_size = old["chunk_size"]
        mine = json.loads(json.dumps(sweep.manifest(old["chunk_size"])))
        if mine != with_defaults(old):
            raise TrainingError(f"sweep folder {out!r} holds a different sweep (other grid or points, seeds or "
                                "config); use another --out or pass --overwrite.")
    else:
        if os.path.exists(out) and os.listdir(out):
            if not overwrite or not os.path.isfile(manifest_path):  # --overwrite replaces a sweep, nothing else
                raise TrainingError(f"sweep folder {out!r} is not empty and holds no sweep (no sweep.json); "
                                    "remove it yourself or choose another --out.")
            if lead:
                import shutil
                shutil.rmtree(out)
        if chunk_size is None:
            chunk_size = auto_chunk_size(sweep.config, total, D, per_run_bytes=tree_bytes(one()))
    if jax.process_count() > 1:  # one chunk size and one folder state for every process
        from jax.experimental import multihost_utils
        chunk_size = int(multihost_utils.broadcast_one_to_all(np.int32(chunk_size)))
        multihost_utils.sync_global_devices("rsprior_jax sweep folder ready")
    if chunk_size < 1 or chunk_size % D:
        raise ValueError(f"chunk size {chunk_size} is invalid; it must be a positive multiple of the device count {D}.")
    try:
        os.makedirs(os.path.join(out, "runs"), exist_ok=True)
    except OSError as e:
        raise TrainingError(f"sweep folder {out!r} is not writable: {e.strerror}.") from None
    if lead:
        atomic_write(manifest_path, json.dumps(sweep.manifest(chunk_size), indent=2))

    def run_file(r):
        return os.path.join(out, "runs", f"run_{r:05d}.json")

    todo = [r for r in range(total) if not os.path.isfile(run_file(r))]
    chunks = [todo[i:i + chunk_size] for i in range(0, len(todo), chunk_size)]
    if len(todo) < total:
        log(f"resuming {out}: {total - len(todo)} of {total} runs done, {len(chunks)} chunk(s) to go")
    if not todo:  # every run finished: the report alone, no trainer (its probe set) and nothing compiled
        return write_report(sweep, out) if lead else []
    trainer = make_train(sweep.config.replace(num_seeds=chunk_size // D))
    init, chunk_fn = _compiled(trainer, mesh)
    # The chunk and init compile in threads of their own while the probe set is made (drivers/ahead.py).
    padded = lambda members: members + [members[-1]] * (chunk_size - len(members))  # noqa: E731  (one compiled shape)
    kept = (*trainer_identity(trainer), "sweep", repr(mesh.devices.tolist()))  # the mesh is in both programs
    runs_shapes = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((chunk_size, *x.shape[1:]), x.dtype), one())
    ahead, init_ahead = chunk_ahead(chunk_fn, init, sweep.init_args(padded(chunks[0])), NamedSharding(mesh, P("runs")),
                                    identity=kept, runs=runs_shapes)
    chunk_fn.ready()  # the probe set explored while the chunk compiles (it compiles from its shapes)
    limit = chunk_limit(sweep.config, trainer.env.config.max_steps)
    manager = ocp.CheckpointManager(os.path.abspath(os.path.join(out, "inflight")),
                                    options=ocp.CheckpointManagerOptions(max_to_keep=1, create=True))
    inflight_path = os.path.join(out, "inflight.json")
    # Every process must take the same branch: the stop is decided by all of them together.
    stopping = lambda: _all_hosts_any(stop())
    def train_chunk(n_chunk, members) -> bool:
        """Train one chunk of runs (from its in-flight checkpoint if any) and write their files; False if stopped."""
        keys, hyp = sweep.init_args(padded(members))
        log(f"chunk {n_chunk + 1}/{len(chunks)}: training runs {members[0]}..{members[-1]}")
        t0 = time.perf_counter()
        args = (_global(mesh, keys), {k: _global(mesh, v) for k, v in hyp.items()})
        steps, elapsed, runs = 0, 0.0, None
        if os.path.isfile(inflight_path) and manager.latest_step() is not None:
            with open(inflight_path) as f:
                info = json.load(f)
            if info["members"] == members and info.get("chunk_size") == chunk_size:
                steps, elapsed = manager.latest_step(), info["elapsed_s"]
                sharding = NamedSharding(mesh, P("runs"))  # restore straight into place, no second copy
                abstract = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding),
                                                  jax.eval_shape(init, *args))
                try:
                    runs = restore_checkpoint(manager, steps, abstract, os.path.join(out, "inflight"))
                except RunFolderError as e:  # damaged, truncated, or another version's RunState
                    log(f"{e} Training runs {members[0]}..{members[-1]} from their start.")
                    steps, elapsed, runs = 0, 0.0, None
                    for step in manager.all_steps():
                        manager.delete(step)
                else:
                    log(f"continuing the interrupted chunk of runs {members[0]}..{members[-1]} at chunk step {steps}")
        # each compiled chunk's seconds and updates (a fresh chunk's runs have none yet: nothing waits for init)
        timeline = UpdateTimeline(np.zeros(chunk_size) if runs is None else _to_host(runs.state_updates), _to_host,
                                  then=imports_begin)
        if runs is None:
            runs = init_ahead.get()(*args)
        finished = budget_reached(sweep.config.episodes, _to_host)
        result = run_chunks(lambda r: ahead.get()(r), runs, timeline, should_stop=stopping, signals=False,
                            start=steps, limit=limit, done=finished)
        runs = result.runs
        # A stop after the step that spent the budget keeps the chunk's results, not its replay: they are written
        # below, and the loop over the chunks stops after them (the stop is still set).
        stopped = result.stopped is not None and not finished(runs)
        if lead:
            os.makedirs(os.path.join(out, "timeline"), exist_ok=True)
            atomic_write(os.path.join(out, "timeline", f"runs_{members[0]:05d}.json"), json.dumps(
                {"members": [members[0], members[-1]], "start_chunk": steps, "stopped": stopped,
                 "chunks": [[round(t, 6), n] for t, n in timeline.chunks]}))
        jax.block_until_ready(runs.episodes)
        wall = elapsed + time.perf_counter() - t0
        if stopped:
            manager.save(result.chunk, args=ocp.args.StandardSave(runs), force=True)
            manager.wait_until_finished()
            if lead:
                inflight = {"members": members, "chunk_size": chunk_size, "elapsed_s": wall}
                atomic_write(inflight_path, json.dumps(inflight))
            log(f"stopped by signal {stop.signal or 'on another host'}; the chunk in flight is saved. "
                "Rerun the same command to continue.")
            return False
        episodes = _to_host(runs.episodes)
        eplog = {f: _to_host(runs.episode_log[f]) for f in LOG_FIELDS}
        diagnostics = {k: _to_host(runs.diagnostics[k]) for k in DIAGNOSTICS}
        state_updates = _to_host(runs.state_updates)
        in_budget = run_budget_env_steps(eplog["env_step"], episodes, _to_host(runs.env_steps),
                                         sweep.config.episodes, sweep.config.num_envs)
        # A representation without State-Net updates has no diagnostics: its probe R^2 is measured now.
        probes = None if sweep.config.representation in C.STATE_UPDATED else \
            {k: _to_host(v) for k, v in trainer.probe_scores(runs).items()}
        finite = np.ones(chunk_size, bool)
        for leaf in jax.tree_util.tree_leaves((runs.q_params, runs.s_params)):
            finite &= np.isfinite(_to_host(leaf)).reshape(chunk_size, -1).all(1)
        if lead:
            for i, (r, res) in enumerate(zip(members, run_results(eplog, episodes))):
                res.update(point=r // sweep.seeds, seed=r % sweep.seeds, diverged=bool(not finite[i]),
                           chunk=members[0], chunk_runs=len(members), chunk_wall_s=wall,
                           wall_s_per_run=wall / len(members), hypers=sweep.run_hypers(r),
                           point_name=sweep.point_names[r // sweep.seeds], state_updates=int(state_updates[i]),
                           budget_env_steps=int(in_budget[i]),
                           diagnostics={k: float(diagnostics[k][i]) for k in DIAGNOSTICS})
                if probes is not None:
                    res["probe_scores"] = {k: float(v[i]) for k, v in probes.items()}
                atomic_write(run_file(r), json.dumps(json_safe(res)))
            if os.path.isfile(inflight_path):
                os.remove(inflight_path)
        for step in manager.all_steps():  # the finished chunk's in-flight state is not needed any more
            manager.delete(step)
        return True

    preload = threading.Thread(target=plots.preload, name="report imports", daemon=True)

    def imports_begin(*_):  # after a chunk: the report's imports begin while the device trains (as in ``train``)
        if preload.ident is None:
            preload.start()

    bar = tqdm(total=total, initial=total - len(todo), desc="sweep runs", unit="run", disable=not progress or not lead,
               dynamic_ncols=True)
    with StopSignals() as stop:
        try:
            for n_chunk, members in enumerate(chunks):
                if not train_chunk(n_chunk, members):
                    break
                bar.update(len(members))
                if stopping():  # a signal after the chunk's last step: results are saved
                    log(f"stopped by signal {stop.signal or 'on another host'} after a finished chunk. "
                        "Rerun the same command to continue.")
                    break
                if max_chunks is not None and n_chunk + 1 >= max_chunks and n_chunk + 1 < len(chunks):
                    log(f"stopped after {max_chunks} chunk(s); rerun the same command to continue.")
                    break
        finally:
            bar.close()
    done = [r for r in range(total) if os.path.isfile(run_file(r))]
    if len(done) < total:
        return []
    return write_report(sweep, out) if lead else []


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m rsprior_jax.sweep", description=__doc__.splitlines()[0])
    p.add_argument("--env", default="env1", help="registered arena name or path of an arena MJCF")
    p.add_argument("--preset", default="default", help="config preset: default (GPU) or tiny (CPU)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--grid", nargs="+", metavar="NAME=V1,V2",
                      help="grid axes, e.g. 'w_causality=5,15 w_repeatability=5,15'")
    what.add_argument("--point", nargs="+", action="append", metavar="NAME [K=V ...]",
                      help="a named point (repeat it): the base hyperparameters with these overrides, "
                           "e.g. --point base --point low_tol reward_change_tol=0.002; not with --grid")
    p.add_argument("--seeds", type=int, default=3, help="seeds per point")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--episodes", type=int, default=None, help="episode budget per run")
    p.add_argument("--out", required=True, help="sweep folder")
    p.add_argument("--chunk-size", type=int, default=None,
                   help="runs per compiled chunk (default: from a memory estimate)")
    p.add_argument("--overwrite", action="store_true", help="replace the sweep folder")
    p.add_argument("--set", nargs="*", metavar="NAME=VALUE", help="static config fields")
    p.add_argument("--env-set", nargs="*", metavar="NAME=VALUE", help="env options")
    p.add_argument("--hyper", nargs="*", metavar="NAME=VALUE", help="base dynamic hyperparameters")
    p.add_argument("--heatmap", default=None, metavar="X,Y", help="the two grid axes of heatmap.png")
    p.add_argument("--distributed", action="store_true", help="call jax.distributed.initialize() first (several hosts)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--max-chunks", type=int, default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    if args.distributed:  # before anything touches a JAX backend
        jax.distributed.initialize()
    try:
        from rsprior_jax import enable_compile_cache
        enable_compile_cache()
        grid = parse_grid(args.grid) if args.grid else {}
        named = parse_points(args.point) if args.point else None
        if args.seeds < 1:
            raise ValueError(f"--seeds {args.seeds} is invalid; it must be a positive integer.")
        heat = tuple(args.heatmap.split(",")) if args.heatmap else None
        if heat and named is not None:
            raise ValueError("--heatmap names two grid axes; it needs --grid, not --point.")
        if heat and (len(heat) != 2 or any(a not in grid for a in heat)):
            raise ValueError(f"--heatmap {args.heatmap!r} must name two grid axes, e.g. {','.join(list(grid)[:2])}.")
        fields = O.parse_pairs(args.set, "--set")
        if args.episodes is not None:
            fields["episodes"] = args.episodes
        cfg, hypers = O.build(args.preset, env=args.env, set=fields, env_set=args.env_set, hyper=args.hyper)
        base = {k: float(v) for k, v in hypers.items()}
        if named is not None:
            named = parse_points(args.point, base)  # now also: two points with the same hyperparameters
        sweep = Sweep(cfg, base, grid, args.seeds, args.seed, named)
        t0 = time.perf_counter()
        rows = run_sweep(sweep, args.out, chunk_size=args.chunk_size, overwrite=args.overwrite,
                         progress=not args.no_progress, max_chunks=args.max_chunks)
        if rows:
            if heat:
                write_report(sweep, args.out, heat)
            print(f"sweep folder: {args.out} ({len(rows)} runs, {time.perf_counter() - t0:.1f} s)")
            with open(os.path.join(args.out, "summary.md")) as f:
                print(next(line for line in f if line.startswith("Best point")).strip())
        return 0
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except TrainingError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # a signal before the chunk loop took SIGINT over (assembly, memory estimate)
        from rsprior_jax.__main__ import interrupted
        interrupted()


if __name__ == "__main__":
    sys.exit(main())
