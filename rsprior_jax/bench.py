"""Throughput benchmark: batched JAX env steps/s against the sequential CPU baseline.

    python -m rsprior_jax.bench                       # batch 256..16384, both physics backends
    python -m rsprior_jax.bench --quick               # CPU-sized run
    python -m rsprior_jax.bench --json results.json   # also write machine-readable results

Env-only throughput: ``jax.vmap(env.step)`` with random actions inside a ``jax.lax.scan``
chunk of ``--scan-length`` steps, jitted with the state donated; one env step is physics +
LiDAR + camera + crash check + reward + auto-reset. Per configuration the chunk is compiled
ahead of time (timed apart), run twice as warm-up, then timed ``--repeats`` times with
``block_until_ready``; the median and the min/max steps/s are reported. The sequential
baseline (``rsprior_jax.baseline.SequentialNavEnv``: CPU MuJoCo, one ``mj_ray`` per beam and
pixel, a Python loop) is measured in the same run, and every batched result is given as a
multiple of it.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import os
import platform
import statistics
import sys
import time

import jax
import numpy as np

from rsprior_jax import envs
from rsprior_jax.baseline import SequentialNavEnv, run_sequential

FULL = {"batch_sizes": (256, 1024, 4096, 16384), "scan_length": 100, "repeats": 5, "seq_steps": 200}
QUICK = {"batch_sizes": (8, 32), "scan_length": 10, "repeats": 2, "seq_steps": 20}
WARMUP_RUNS = 2


def _rates(times, n_steps) -> dict:
    """Wall times [s] of runs of `n_steps` env steps -> steps/s median, min, max."""
    rates = [n_steps / t for t in times]
    return {"median": statistics.median(rates), "min": min(rates), "max": max(rates)}


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def device_info() -> dict:
    dev = jax.devices()[0]
    return {"platform": dev.platform, "device_kind": dev.device_kind, "device_count": jax.device_count(),
            "host": platform.node(), "host_cpus": os.cpu_count(), "host_processor": platform.processor() or platform.machine()}


def env_chunk(env, batch_size: int, scan_length: int):
    """jit(state, key) -> state after `scan_length` vmapped env steps with random actions."""
    step = jax.vmap(env.step)

    def chunk(state, key):
        def body(s, k):
            return step(s, jax.random.randint(k, (batch_size,), 0, env.num_actions)), None
        state, _ = jax.lax.scan(body, state, jax.random.split(key, scan_length))
        return state

    return jax.jit(chunk, donate_argnums=0)


def bench_env(env, batch_size: int, scan_length: int, repeats: int, warmup: int = WARMUP_RUNS, seed: int = 0) -> dict:
    """Env-only steps/s of `env` (a ``NavEnv``) at one batch size."""
    key = jax.random.PRNGKey(seed)
    key, k_reset = jax.random.split(key)
    state = jax.block_until_ready(jax.jit(jax.vmap(env.reset))(jax.random.split(k_reset, batch_size)))
    start = time.perf_counter()
    run = env_chunk(env, batch_size, scan_length).lower(state, key).compile()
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
    return {"physics": env.config.physics, "batch_size": batch_size, "scan_length": scan_length,
            "env_steps_per_run": batch_size * scan_length, "compile_s": compile_s, "warmup_runs": warmup,
            "times_s": times, "steps_per_s": _rates(times, batch_size * scan_length)}


def bench_sequential(env_name: str, steps: int, repeats: int, seed: int = 0, **overrides) -> dict:
    """Steps/s of the sequential CPU baseline (random actions, Python loop), median of repeats."""
    env = SequentialNavEnv(env_name, **overrides)
    rng = np.random.default_rng(seed)
    policy = lambda obs: int(rng.integers(env.num_actions))
    run_sequential(env, policy, min(steps, 10), seed=seed)  # warm-up (caches, first allocations)
    rates = [run_sequential(env, policy, steps, seed=seed + 1 + i) for i in range(repeats)]
    times = [steps / r for r in rates]
    return {"backend": "mujoco CPU (mj_step, mj_ray per beam/pixel)", "steps_per_run": steps,
            "times_s": times, "steps_per_s": _rates(times, steps)}


def _ints(text):
    return tuple(int(x) for x in text.split(",") if x.strip())


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m rsprior_jax.bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="env1", help="registered env name or arena MJCF path (default env1)")
    p.add_argument("--physics", default=",".join(("kinematic", "mjx")),
                   help="comma-separated physics backends (default kinematic,mjx)")
    p.add_argument("--batch-sizes", type=_ints, default=None,
                   help=f"comma-separated batch sizes (default {','.join(map(str, FULL['batch_sizes']))}; quick {','.join(map(str, QUICK['batch_sizes']))})")
    p.add_argument("--scan-length", type=int, default=None, help=f"env steps per jitted scan chunk (default {FULL['scan_length']}; quick {QUICK['scan_length']})")
    p.add_argument("--repeats", type=int, default=None, help=f"timed repeats (default {FULL['repeats']}; quick {QUICK['repeats']})")
    p.add_argument("--seq-steps", type=int, default=None, help=f"steps per sequential baseline run (default {FULL['seq_steps']}; quick {QUICK['seq_steps']})")
    p.add_argument("--no-sequential", action="store_true", help="skip the sequential baseline")
    p.add_argument("--n-beams", type=int, default=None, help="LiDAR beams (default: the env's, 360)")
    p.add_argument("--camera-width", type=int, default=None)
    p.add_argument("--camera-height", type=int, default=None)
    p.add_argument("--substeps", type=int, default=None, help="physics substeps per control step (default: the env's, 4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="CPU-sized run: small batches, short chunks, few repeats")
    p.add_argument("--json", metavar="PATH", help="write all results as JSON to PATH")
    args = p.parse_args(argv)
    for name, value in (QUICK if args.quick else FULL).items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    args.physics = tuple(x.strip() for x in args.physics.split(",") if x.strip())
    for name in ("scan_length", "repeats", "seq_steps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    if not args.batch_sizes or min(args.batch_sizes) < 1:
        p.error("--batch-sizes needs positive integers")
    return args


def _table(report) -> str:
    dev, cfg = report["device"], report["config"]
    lines = [f"device: {dev['device_kind']} ({dev['platform']}) x{dev['device_count']}; host {dev['host_processor']}, "
             f"{dev['host_cpus']} CPUs; jax {report['versions']['jax']}, mujoco {report['versions']['mujoco']}",
             f"env {cfg['env']}: {cfg['n_beams']} beams, camera {cfg['camera_width']}x{cfg['camera_height']}, "
             f"{cfg['substeps']} substeps; scan length {cfg['scan_length']}, {cfg['repeats']} repeats",
             f"{'physics':<12}{'batch':>7}{'compile s':>11}{'steps/s':>13}{'min':>13}{'max':>13}{'x seq':>9}"]
    seq = report.get("sequential")
    if seq:
        r = seq["steps_per_s"]
        lines.append(f"{'sequential':<12}{1:>7}{'-':>11}{r['median']:>13,.1f}{r['min']:>13,.1f}{r['max']:>13,.1f}{1.0:>9.1f}")
    for res in report["env"]:
        if "error" in res:
            lines.append(f"{res['physics']:<12}{res['batch_size']:>7}  failed: {res['error']}")
            continue
        r = res["steps_per_s"]
        ratio = f"{res['speedup_vs_sequential']:>9.1f}" if res.get("speedup_vs_sequential") else f"{'-':>9}"
        lines.append(f"{res['physics']:<12}{res['batch_size']:>7}{res['compile_s']:>11.1f}{r['median']:>13,.1f}"
                     f"{r['min']:>13,.1f}{r['max']:>13,.1f}{ratio}")
    return "\n".join(lines)


def main(argv=None) -> dict:
    args = parse_args(argv)
    overrides = {k: getattr(args, k) for k in ("n_beams", "camera_width", "camera_height", "substeps")
                 if getattr(args, k) is not None}
    config = envs.env_config(**overrides)  # validates the overrides
    report = {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": device_info(), "versions": _versions(), "argv": list(sys.argv[1:] if argv is None else argv),
        "config": {"env": args.env, "n_beams": config.n_beams, "camera_width": config.camera_width,
                   "camera_height": config.camera_height, "camera_fov": config.camera_fov,
                   "substeps": config.substeps, "scan_length": args.scan_length, "repeats": args.repeats,
                   "warmup_runs": WARMUP_RUNS, "batch_sizes": list(args.batch_sizes), "physics": list(args.physics),
                   "sequential_steps": None if args.no_sequential else args.seq_steps, "seed": args.seed},
        "sequential": None, "env": [],
    }
    if not args.no_sequential:
        print(f"sequential baseline: {args.repeats} x {args.seq_steps} steps ...", file=sys.stderr, flush=True)
        report["sequential"] = bench_sequential(args.env, args.seq_steps, args.repeats, args.seed, **overrides)
    seq_rate = report["sequential"]["steps_per_s"]["median"] if report["sequential"] else None
    for physics in args.physics:
        env = envs.make(args.env, physics=physics, **overrides)
        for batch in args.batch_sizes:
            print(f"{physics}, batch {batch} ...", file=sys.stderr, flush=True)
            try:
                res = bench_env(env, batch, args.scan_length, args.repeats, seed=args.seed)
            except jax.errors.JaxRuntimeError as e:  # out of device memory at a big batch: note it, go on
                if "RESOURCE_EXHAUSTED" not in str(e):
                    raise
                res = {"physics": physics, "batch_size": batch, "error": str(e).splitlines()[0][:200]}
            if seq_rate and "error" not in res:
                res["speedup_vs_sequential"] = res["steps_per_s"]["median"] / seq_rate
            report["env"].append(res)
    print(_table(report))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
        print(f"wrote {args.json}")
    return report


if __name__ == "__main__":
    main()
