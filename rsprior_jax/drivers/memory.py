"""Device memory of the training state, known before anything compiles (``jax.eval_shape``).

The train command refuses a run whose state cannot fit (``check_fits``); the sweep sizes its
chunks of runs from the same figures (``auto_chunk_size``).
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import exports
from rsprior_jax.config import DEFAULT_HYPERS
from rsprior_jax.drivers.ahead import trainer_identity
from rsprior_jax.train import make_train

# The live set of a chunk in copies of the state: the donated input and its output share
# buffers; the replay gathers, the State-Net update's batch and the scan carries add
# temporaries. XLA's memory analysis of the default preset's chunk on the CPU gives 1.075
# (578 MiB of state per run, 42 MiB of temporaries); 1.5 leaves room for other backends.
MEMORY_FACTOR = 1.5


def tree_bytes(tree) -> int:
    """Bytes of the arrays (or ``ShapeDtypeStruct``s) of a pytree."""
    return sum(int(np.prod(x.shape)) * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree))


def state_shapes(trainer, num_runs: int):
    """`num_runs` runs' training state (replay, nets, optimisers, env, log) of ``trainer`` as ``jax.ShapeDtypeStruct``
    leaves, each with the leading run axis; abstract evaluation only: nothing is allocated or compiled."""
    hyp = {k: jax.ShapeDtypeStruct((num_runs,), jnp.float32) for k in DEFAULT_HYPERS}
    keys = jax.ShapeDtypeStruct((num_runs, 2), jnp.uint32)
    return jax.eval_shape(trainer.init, keys, hyp)


def state_bytes(trainer, num_runs: int) -> int:
    """Exact size of `num_runs` runs' training state of ``trainer`` (``state_shapes``)."""
    return tree_bytes(state_shapes(trainer, num_runs))


def device_budget_bytes(host_fraction: float = 0.25) -> int:
    """Memory one device may give the runs: its allocator's free limit, or on the CPU `host_fraction`
    of host RAM shared by the local devices."""
    stats = jax.local_devices()[0].memory_stats() or {}
    if "bytes_limit" in stats:
        return int(stats["bytes_limit"] - stats.get("bytes_in_use", 0))
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return int(ram * host_fraction) // max(1, jax.local_device_count())


def _gib(n: float) -> str:
    return f"{n / 2**30:.1f} GiB" if n >= 2**28 else f"{n / 2**20:.0f} MiB"


def check_fits(trainer, budget: int | None = None, shapes=None) -> int:
    """Raise ValueError (one sentence naming the size and the limit) if the state of ``trainer.config.num_seeds``
    runs, times ``MEMORY_FACTOR``, exceeds `budget` (default: ``device_budget_bytes(0.5)``); else its bytes.
    `shapes`: that state's shapes where the caller has them (``jax.ShapeDtypeStruct`` leaves), else ``state_shapes``."""
    R = trainer.config.num_seeds
    need = state_bytes(trainer, R) if shapes is None else tree_bytes(shapes)
    # One run trains on one device; on the CPU half of RAM: the rest is the host's.
    budget = device_budget_bytes(0.5) if budget is None else budget
    if need * MEMORY_FACTOR > budget:
        fit = int(budget // (MEMORY_FACTOR * need / R))
        raise ValueError(f"{R} seeds need about {_gib(need * MEMORY_FACTOR)} of device memory (training state "
                         f"{_gib(need)} x {MEMORY_FACTOR}) but {jax.local_devices()[0].platform} device 0 offers "
                         f"{_gib(budget)}; use at most {fit} seeds, or a smaller buffer_capacity or num_envs.")
    return need


def one_run(config):
    """One run's training state (replay, nets, optimisers, env, log) as ``jax.ShapeDtypeStruct`` leaves with a run
    axis of 1, no compile: traced once (``state_shapes``) and then read from the compile cache's folder
    (``exports.kept_shapes``). A run's state does not depend on how many runs train beside it."""
    trainer = make_train(config.replace(num_seeds=1))
    return exports.kept_shapes("one_run", trainer_identity(trainer), lambda: state_shapes(trainer, 1))


def bytes_per_run(config) -> int:
    """Exact size of one run's training state, no compile."""
    return tree_bytes(one_run(config))


def auto_chunk_size(config, total_runs, n_devices, budget=None, per_run_bytes=None) -> int:
    """Runs per chunk: what fits MEMORY_FACTOR x the state (`per_run_bytes`, default ``bytes_per_run``) on each
    device, a multiple of n_devices."""
    per_run = (bytes_per_run(config) if per_run_bytes is None else per_run_bytes) * MEMORY_FACTOR
    budget = device_budget_bytes() if budget is None else budget
    per_device = max(1, int(budget // per_run))
    need = math.ceil(total_runs / n_devices)
    return min(per_device, need) * n_devices
