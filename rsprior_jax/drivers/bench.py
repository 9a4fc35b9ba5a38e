"""Throughput benchmark: batched JAX env steps/s against the sequential CPU baseline.

    python -m rsprior_jax.bench                       # batch 256..16384, both physics backends
    python -m rsprior_jax.bench --quick               # CPU-sized run
    python -m rsprior_jax.bench --json results.json   # also write machine-readable results

Env-only throughput: ``env.step_batch`` (``--step batch``, the default: the next episodes'
first observations only where episodes ended) or ``jax.vmap(env.step)`` (``--step vmap``:
every env observed twice per step) with random actions inside a ``jax.lax.scan``
chunk of ``--scan-length`` steps, jitted with the state donated; one env step is physics +
LiDAR + camera + crash check + reward + auto-reset. Per configuration the chunk is compiled
ahead of time (timed apart), run twice as warm-up, then timed ``--repeats`` times with
``block_until_ready``; the median and the min/max steps/s are reported. The sequential
baseline (``baseline.SequentialNavEnv``: CPU MuJoCo, one ``mj_ray`` per beam and
pixel, a Python loop) is measured in the same run, and every batched result is given as a
multiple of it.

Training (``--sections train``): the full training program of the chosen preset
(``--preset``; default for a GPU, ``tiny`` with ``--quick``) is compiled (timed), then run to
its episode budget (the 1200-episode env1 run on the default preset); reported are the wall
time including compile, the amortised env-steps/s over the whole run (State-Net updates included at their
schedule; every lockstep slot counted) and over the runs' budgets alone (``measure.budget_env_steps``), the median
chunk rate after two warm-up chunks, and peak device memory. ``--sections runs`` trains the same
budget with several numbers of vmapped runs (``--runs``) and reports runs/s. The sequential training baseline
(``baseline.SequentialLearner``: one CPU MuJoCo env, NumPy replay, the same nets
jitted per call) runs ``--seq-train-steps`` steps; its State-Net update is timed apart and
amortised at the trainer's schedule, and its 1200-episode wall time is extrapolated from the
batched run's mean episode length (labelled as an estimate).

State-Net update (``--sections state_update``): the preset is trained up to its first State-Net update
(so the replay holds what it holds then), and then one update event is timed apart, each compiled ahead
of time, warmed up and repeated: one run's E gradient steps, the refresh of its cached states, and the R
runs' E steps one after another (``lax.map``, what ``state_update_mode="map"`` does when all are due)
and all at once (``vmap``, what "vmap" and "coalesce" do); ``--no-update-parts`` skips these and the
training to the first update. Then the same short training (``--episodes``, default the first two
State-Net updates of the preset's schedule) runs under each of ``state_update_mode`` "map", "vmap" and
"coalesce" (``--modes`` picks them and their order) in the same process, from the same initial state:
each chunk compiled ahead of time (timed), two warm-up chunks, then the training timed up to
``min(--repeats, 3)`` times (median); reported per mode are the amortised env-steps/s (env steps the
runs took, a waiting run's steps not counted, over the chunks' wall time) and of the runs' budgets alone
(``budget_env_steps_per_s``), the lockstep steps, the
update events (chunks with a State-Net update, their median time and that of the chunks without),
each run's episode count and State-Net updates, and a digest of the learned parameters per training
(``repeats_bit_identical``: the repeats of one seed computed the same run bit for bit).

Profile (``--sections profile``, not in the default sections): after two warm-up chunks the preset's
training chunks (up to the preset's own episode budget, whatever ``--episodes``) are traced one by one
with ``jax.profiler.trace`` (a Perfetto trace per chunk, under
``--profile-dir``) until one chunk without and one with a State-Net update are kept; for each, the
kernels (device ops; on a CPU, the XLA ops of its worker threads) are ranked by total time. A
``while``/``cond``/``call`` op contains the ops of its body, which are counted again on their own. Each
ranked kernel also lists the HLO instructions that launched it most (the trace's ``hlo_op``), with their JAX
ops and definitions: a cuDNN/cuBLAS kernel or a device copy names no op of its own.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

import jax
import numpy as np

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax import envs
from rsprior_jax.drivers.baseline import SequentialNavEnv, run_sequential
from rsprior_jax.drivers.bench_profile import bench_profile
from rsprior_jax.drivers.bench_state_update import bench_state_update, check_state_update
from rsprior_jax.drivers.bench_table import table
from rsprior_jax.drivers.loop import budget_reached, run_chunks
from rsprior_jax.drivers.measure import (WARMUP_RUNS, budget_env_steps, device_info, positive_ints, program_memory,
                                         rates_of, versions)
from rsprior_jax.rundir import atomic_write
from rsprior_jax.schedule import chunk_limit
from rsprior_jax.train import init_args, make_train

FULL = {"batch_sizes": (256, 1024, 4096, 16384), "scan_length": 100, "repeats": 5, "seq_steps": 200,
        "preset": "default", "runs": (1, 3, 48, 192), "seq_train_steps": 300, "episodes": None}
QUICK = {"batch_sizes": (8, 32), "scan_length": 10, "repeats": 2, "seq_steps": 20,
         "preset": "tiny", "runs": (1, 2), "seq_train_steps": 40, "episodes": None}
SECTIONS = ("env", "train", "runs", "seq_train", "state_update", "profile")
DEFAULT_SECTIONS = ("env", "train", "runs", "seq_train", "state_update")


def env_chunk(env, batch_size: int, scan_length: int, step_kind: str = "batch"):
    """jit(state, key) -> state after `scan_length` batched env steps with random actions."""
    step = env.step_batch if step_kind == "batch" else jax.vmap(env.step)

    def chunk(state, key):
        def body(s, k):
            return step(s, jax.random.randint(k, (batch_size,), 0, env.num_actions)), None
        state, _ = jax.lax.scan(body, state, jax.random.split(key, scan_length))
        return state

    return jax.jit(chunk, donate_argnums=0)


def bench_env(env, batch_size: int, scan_length: int, repeats: int, warmup: int = WARMUP_RUNS, seed: int = 0,
              step_kind: str = "batch") -> dict:
    """Env-only steps/s of `env` (a ``NavEnv``) at one batch size."""
    key = jax.random.PRNGKey(seed)
    key, k_reset = jax.random.split(key)
    state = jax.block_until_ready(jax.jit(jax.vmap(env.reset))(jax.random.split(k_reset, batch_size)))
    start = time.perf_counter()
    run = env_chunk(env, batch_size, scan_length, step_kind).lower(state, key).compile()
    compile_s = time.perf_counter() - start
    for _ in range(warmup):
        key, k = jax.random.split(key)
        state = jax.block_until_ready(run(state, k))
    times = []
    for _ in range(repeats):
        key, k = jax.random.split(key)
        start = time.perf_counter()
        state = jax.block_until_ready(run(state, k))
        times.append(time.perf_counter() - start)
    if not np.all(np.isfinite(np.asarray(state.qpos))):
        raise RuntimeError(f"non-finite robot poses after the {env.config.physics} benchmark at batch {batch_size}.")
    return {"physics": env.config.physics, "step": step_kind, "batch_size": batch_size, "scan_length": scan_length,
            "env_steps_per_run": batch_size * scan_length, "compile_s": compile_s, "warmup_runs": warmup,
            "times_s": times, "steps_per_s": rates_of(times, batch_size * scan_length)}


def bench_sequential(env_name: str, steps: int, repeats: int, seed: int = 0, **overrides) -> dict:
    """Steps/s of the sequential CPU baseline (random actions, Python loop), median of repeats."""
    env = SequentialNavEnv(env_name, **overrides)
    rng = np.random.default_rng(seed)
    policy = lambda obs: int(rng.integers(env.num_actions))
    run_sequential(env, policy, min(steps, 10), seed=seed)  # warm-up (caches, first allocations)
    rates = [run_sequential(env, policy, steps, seed=seed + 1 + i) for i in range(repeats)]
    times = [steps / r for r in rates]
    return {"backend": "mujoco CPU (mj_step, mj_ray per beam/pixel)", "steps_per_run": steps,
            "times_s": times, "steps_per_s": rates_of(times, steps)}


def bench_train(config, seed: int = 0, warmup_chunks: int = WARMUP_RUNS) -> dict:
    """One training program run to its episode budget: compile, wall time, rates, memory."""
    start = time.perf_counter()
    trainer = make_train(config)
    R = config.num_seeds
    runs = jax.block_until_ready(trainer.init(*init_args(config, C.hypers(), seed)))
    t0 = time.perf_counter()
    compiled = trainer.chunk.lower(runs).compile()
    compile_s = time.perf_counter() - t0
    steps_per_chunk = config.chunk_steps * config.num_envs * R
    times = []
    runs = run_chunks(compiled, runs, lambda _i, _runs, _m, seconds: times.append(seconds), signals=False,
                      done=budget_reached(config.episodes),
                      limit=chunk_limit(config, trainer.env.config.max_steps)).runs
    wall = time.perf_counter() - start
    lengths = np.asarray(runs.episode_log["length"])
    in_budget = budget_env_steps(runs, config.episodes, config.num_envs)
    steady = times[warmup_chunks:] or times
    stats = jax.devices()[0].memory_stats() or {}
    shown = ("env", "env_overrides", "representation", "cache_features", "state_update_mode", "num_seeds", "num_envs",
             "episodes", "chunk_steps", "updates_per_step", "batch_size", "state_update_every", "state_update_steps")
    return {"preset_config": {k: getattr(config, k) for k in shown},
            "compile_s": compile_s, "wall_s": wall, "chunks": len(times), "chunk_s_total": sum(times),
            "env_steps": steps_per_chunk * len(times),
            "amortised_steps_per_s": steps_per_chunk * len(times) / sum(times),
            "budget_env_steps": in_budget,
            "budget_steps_per_s": in_budget / sum(times),
            "steady_steps_per_s": rates_of(steady, steps_per_chunk),
            "mean_episode_length": float(lengths[lengths > 0].mean()),
            "runs_per_s": R / wall, "runs_per_s_excluding_compile": R / sum(times),
            "peak_bytes_in_use": stats.get("peak_bytes_in_use"), "memory_analysis": program_memory(compiled),
            "state_updates": np.asarray(runs.state_updates).tolist(),
            "finished": bool(int(np.asarray(runs.episodes).min()) >= config.episodes)}


def bench_sequential_train(config, steps: int, seed: int = 0, episode_length: float | None = None) -> dict:
    """Steps/s of ``SequentialLearner`` with its State-Net update amortised at the trainer's schedule."""
    from rsprior_jax.drivers.baseline import SequentialLearner

    learner = SequentialLearner(config, seed=seed)
    warm = config.batch_size + config.num_envs + 5  # fill a batch and compile the update
    for _ in range(warm):
        learner.step(eps=1.0)
    start = time.perf_counter()
    for _ in range(steps):
        learner.step()
    step_s = (time.perf_counter() - start) / steps
    update_s = learner.time_state_update() if config.representation == "priors" else 0.0
    L = episode_length or (float(np.mean(learner.episode_lengths)) if learner.episode_lengths else
                           float(learner.env.config.max_steps))
    per_step = step_s + update_s / (config.state_update_every * L)
    return {"backend": "mujoco CPU env + NumPy replay + jitted nets, Python loop", "steps": steps,
            "step_s": step_s, "state_update_s": update_s, "episode_length_used": L,
            "amortised_steps_per_s": 1.0 / per_step,
            "estimated_run_wall_s": config.episodes * L * per_step}


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m rsprior_jax.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="env1", help="registered env name or arena MJCF path (default env1)")
    p.add_argument("--physics", default=",".join(("kinematic", "mjx")),
                   help="comma-separated physics backends (default kinematic,mjx)")
    p.add_argument("--batch-sizes", type=positive_ints("--batch-sizes", "256,1024"), default=None,
                   help=f"comma-separated batch sizes (default {','.join(map(str, FULL['batch_sizes']))}; "
                        f"quick {','.join(map(str, QUICK['batch_sizes']))})")
    p.add_argument("--scan-length", type=int, default=None,
                   help=f"env steps per jitted scan chunk (default {FULL['scan_length']}; "
                        f"quick {QUICK['scan_length']})")
    p.add_argument("--repeats", type=int, default=None,
                   help=f"timed repeats (default {FULL['repeats']}; quick {QUICK['repeats']})")
    p.add_argument("--seq-steps", type=int, default=None,
                   help=f"steps per sequential baseline run (default {FULL['seq_steps']}; quick {QUICK['seq_steps']})")
    p.add_argument("--step", default="batch",
                   help="env step(s) to time: batch (env.step_batch), vmap (jax.vmap(env.step)), or both: batch,vmap")
    p.add_argument("--no-sequential", action="store_true", help="skip the sequential baseline")
    p.add_argument("--n-beams", type=int, default=None, help="LiDAR beams (default: the env's, 360)")
    p.add_argument("--camera-width", type=int, default=None)
    p.add_argument("--camera-height", type=int, default=None)
    p.add_argument("--substeps", type=int, default=None,
                   help="physics substeps per control step (default: the env's, 4)")
    p.add_argument("--sections", default=",".join(DEFAULT_SECTIONS),
                   help=f"comma-separated measurements (default {','.join(DEFAULT_SECTIONS)}; "
                        f"also: {','.join(sorted(set(SECTIONS) - set(DEFAULT_SECTIONS)))})")
    p.add_argument("--modes", default=",".join(C.STATE_UPDATE_MODES),
                   help="state_update section: the state_update_mode trainings to run, in this order "
                        f"(default {','.join(C.STATE_UPDATE_MODES)})")
    p.add_argument("--no-update-parts", dest="update_parts", action="store_false",
                   help="state_update section: only the --modes trainings (not one update event's parts)")
    p.add_argument("--profile-dir", default="bench_profile",
                   help="folder of the profile section's traces (default bench_profile; replaced if it holds traces)")
    p.add_argument("--profile-top", type=int, default=15, help="kernels listed per traced chunk (default 15)")
    p.add_argument("--preset", default=None,
                   help="training preset of the train/runs sections (default default; quick tiny)")
    p.add_argument("--episodes", type=int, default=None,
                   help="episode budget of the train/runs sections (default: the preset's)")
    p.add_argument("--runs", type=positive_ints("--runs", "1,10"), default=None,
                   help=f"numbers of vmapped runs of the runs section (default {','.join(map(str, FULL['runs']))}; "
                        f"quick {','.join(map(str, QUICK['runs']))})")
    p.add_argument("--seq-train-steps", type=int, default=None, help="steps of the sequential training baseline")
    p.add_argument("--set", nargs="*", metavar="NAME=VALUE", default=None,
                   help="static training config fields for the train/runs sections, "
                        "e.g. cache_features=false state_update_mode=map")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="CPU-sized run: small batches, short chunks, few repeats")
    p.add_argument("--json", metavar="PATH", help="write all results as JSON to PATH")
    args = p.parse_args(argv)
    for name, value in (QUICK if args.quick else FULL).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.physics = tuple(x.strip() for x in args.physics.split(",") if x.strip())
    args.sections = tuple(x.strip() for x in args.sections.split(",") if x.strip())
    args.step = tuple(x.strip() for x in args.step.split(",") if x.strip())
    if not args.step or set(args.step) - {"batch", "vmap"}:
        p.error("--step takes batch, vmap or batch,vmap")
    args.modes = tuple(x.strip() for x in args.modes.split(",") if x.strip())
    if not args.modes or set(args.modes) - set(C.STATE_UPDATE_MODES) or len(set(args.modes)) < len(args.modes):
        p.error(f"--modes takes distinct names of {', '.join(C.STATE_UPDATE_MODES)}; got {','.join(args.modes)!r}")
    unknown = sorted(set(args.sections) - set(SECTIONS))
    if unknown:
        p.error(f"unknown section(s) {', '.join(unknown)}; use some of {', '.join(SECTIONS)}")
    for name in ("scan_length", "repeats", "seq_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    if os.environ.get("RSPRIOR_JAX_CACHE"):  # opt-in: compile times then measure cache hits
        jax.config.update("jax_compilation_cache_dir", os.environ["RSPRIOR_JAX_CACHE"])
    overrides = {k: getattr(args, k) for k in ("n_beams", "camera_width", "camera_height", "substeps")
                 if getattr(args, k) is not None}
    config = envs.env_config(**overrides)  # validates the overrides
    report = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": device_info(), "versions": versions(), "argv": list(sys.argv[1:] if argv is None else argv),
        "config": {"env": args.env, "n_beams": config.n_beams, "camera_width": config.camera_width,
                   "camera_height": config.camera_height, "camera_fov": config.camera_fov,
                   "substeps": config.substeps, "scan_length": args.scan_length, "repeats": args.repeats,
                   "warmup_runs": WARMUP_RUNS, "batch_sizes": list(args.batch_sizes), "physics": list(args.physics),
                   "sequential_steps": None if args.no_sequential else args.seq_steps, "seed": args.seed,
                   "sections": list(args.sections), "preset": args.preset},
        "sequential": None, "env": [],
    }
    def save(partial=True):  # the JSON after each section: a bench stopped at its time limit keeps what it measured
        if args.json:  # through a temporary file: a stop while writing leaves the last whole file
            atomic_write(args.json, json.dumps(dict(report, partial=True) if partial else report, indent=2))

    if "env" in args.sections:
        if not args.no_sequential:
            print(f"sequential baseline: {args.repeats} x {args.seq_steps} steps ...", file=sys.stderr, flush=True)
            report["sequential"] = bench_sequential(args.env, args.seq_steps, args.repeats, args.seed, **overrides)
            save()
        seq_rate = report["sequential"]["steps_per_s"]["median"] if report["sequential"] else None
        for physics, step_kind in [(p, s) for p in args.physics for s in args.step]:
            env = envs.make(args.env, physics=physics, **overrides)
            for batch in args.batch_sizes:
                print(f"{physics} ({step_kind} step), batch {batch} ...", file=sys.stderr, flush=True)
                try:
                    res = bench_env(env, batch, args.scan_length, args.repeats, seed=args.seed, step_kind=step_kind)
                except jax.errors.JaxRuntimeError as e:  # out of device memory at a big batch: note it, go on
                    if "RESOURCE_EXHAUSTED" not in str(e):
                        raise
                    res = {"physics": physics, "step": step_kind, "batch_size": batch,
                           "error": str(e).splitlines()[0][:200]}
                if seq_rate and "error" not in res:
                    res["speedup_vs_sequential"] = res["steps_per_s"]["median"] / seq_rate
                report["env"].append(res)
                save()
    if {"train", "runs", "seq_train", "state_update", "profile"} & set(args.sections):
        fields = {"episodes": args.episodes} if args.episodes else {}
        fields.update(O.parse_pairs(args.set, "--set"))
        tcfg, _ = O.build(args.preset, env=args.env, set=fields, env_set=overrides)
        if "state_update" in args.sections:  # refused before the other sections spend their time
            try:
                check_state_update(tcfg)
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                raise SystemExit(2)
        if "train" in args.sections:
            print(f"training, preset {args.preset}: {tcfg.num_seeds} runs x {tcfg.episodes} episodes ...",
                  file=sys.stderr, flush=True)
            report["train"] = bench_train(tcfg, args.seed)
            save()
        if "runs" in args.sections:
            report["runs"] = []
            for R in args.runs:
                print(f"training {R} vmapped runs ...", file=sys.stderr, flush=True)
                res = bench_train(tcfg.replace(num_seeds=R), args.seed)
                kept = ("compile_s", "wall_s", "chunk_s_total", "runs_per_s", "runs_per_s_excluding_compile",
                        "amortised_steps_per_s", "peak_bytes_in_use", "mean_episode_length")
                report["runs"].append({k: res[k] for k in kept} | {"num_runs": R})
                save()
        if "seq_train" in args.sections:
            print(f"sequential training baseline: {args.seq_train_steps} steps ...", file=sys.stderr, flush=True)
            L = report.get("train", {}).get("mean_episode_length") or next(
                (r["mean_episode_length"] for r in report.get("runs", [])), None)
            report["seq_train"] = bench_sequential_train(tcfg, args.seq_train_steps, args.seed, L)
            seq = report["seq_train"]["amortised_steps_per_s"]
            if "train" in report:
                report["train"]["speedup_vs_sequential"] = report["train"]["amortised_steps_per_s"] / seq
            for r in report.get("runs", []):
                r["speedup_vs_sequential_runs"] = r["runs_per_s"] * report["seq_train"]["estimated_run_wall_s"]
            save()
        if "state_update" in args.sections:
            print(f"State-Net update of {tcfg.num_seeds} runs ...", file=sys.stderr, flush=True)
            def keep_part(part):
                report["state_update"] = part
                save()

            report["state_update"] = bench_state_update(tcfg, args.seed, args.repeats, args.episodes, keep_part,
                                                        modes=args.modes, parts=args.update_parts)
        if "profile" in args.sections:
            print(f"profile of {tcfg.num_seeds} runs' chunks into {args.profile_dir} ...", file=sys.stderr, flush=True)
            # the preset's own episode budget (not --episodes): the traced chunks must reach a State-Net update
            def keep_profile(part):
                report["profile"] = part
                save()

            report["profile"] = bench_profile(tcfg.replace(episodes=C.PRESETS[args.preset].episodes),
                                              args.profile_dir, args.seed, args.profile_top, on_kind=keep_profile)
    print(table(report))
    if args.json:
        save(partial=False)
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()
