"""What every benchmark section shares: warm-up count, rates, the device and package versions, timing
of one compiled function, the compiled program's memory, the parser of a comma-separated size list, and
the progress notes on stderr."""

from __future__ import annotations

import argparse
import importlib.metadata
import os
import platform
import statistics
import sys
import time

import jax
import numpy as np

WARMUP_RUNS = 2
_START = time.perf_counter()


def note(message: str) -> None:
    """One progress line on stderr, stamped with the seconds since the benchmark started, so that a bench
    stopped at a time limit shows which phase took the time."""
    print(f"[{time.perf_counter() - _START:7.1f} s] {message}", file=sys.stderr, flush=True)


def positive_ints(flag: str, example: str):
    """An argparse ``type`` for ``flag``: positive integers separated by commas, e.g. ``example``."""
    def parse(text: str) -> tuple[int, ...]:
        try:
            values = tuple(int(x) for x in text.split(",") if x.strip())
        except ValueError:
            values = ()
        if not values or min(values) < 1:
            raise argparse.ArgumentTypeError(
                f"{flag} {text!r}: give positive integers separated by commas, e.g. {example}.")
        return values
    return parse


def spread(values) -> dict:
    """Median, min and max of `values`."""
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def rates_of(times, n_steps) -> dict:
    """Wall times [s] of runs of `n_steps` env steps -> steps/s median, min, max."""
    return spread([n_steps / t for t in times])


def run_budget_env_steps(logged_steps, done, env_steps, episodes: int, num_envs: int) -> np.ndarray:
    """[R] the env steps each run took up to its budget's last episode: its step count when its `episodes`-th
    episode ended (`logged_steps` [R, episodes]: the episode log's ``env_step``; `done` [R]: episodes completed), or,
    short of its budget, all its steps (`env_steps` [R]), times `num_envs`. Lockstep training keeps a finished
    run's envs stepping, without DDQN updates, until the last run is done; those steps are in no run's budget."""
    logged_steps, done = np.asarray(logged_steps), np.asarray(done)
    steps = np.where(done >= episodes, logged_steps[:, episodes - 1], np.asarray(env_steps))
    return steps.astype(np.int64) * num_envs


def budget_env_steps(runs, episodes: int, num_envs: int) -> int:
    """The runs' env steps in their budgets, all runs together (``run_budget_env_steps``)."""
    return int(run_budget_env_steps(runs.episode_log["env_step"], runs.episodes, runs.env_steps, episodes,
                                    num_envs).sum())


def versions() -> dict:
    """Python and the versions of the packages a measurement depends on."""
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
            "host": platform.node(), "host_cpus": os.cpu_count(),
            "host_processor": platform.processor() or platform.machine()}


def program_memory(compiled) -> dict:
    try:
        m = compiled.memory_analysis()
    except Exception:  # not every backend reports it
        return {}
    return {k: int(getattr(m, k)) for k in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes",
                                             "generated_code_size_in_bytes") if hasattr(m, k)}


def timed_call(fn, *args, repeats: int, warmup: int = WARMUP_RUNS) -> dict:
    """Compile ``fn`` for ``args`` (timed), run it ``warmup`` times, then time ``repeats`` calls."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return {"compile_s": compile_s, "median_s": statistics.median(times), "min_s": min(times), "max_s": max(times)}
