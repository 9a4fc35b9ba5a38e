"""The vmapped State-Net gradient steps of R runs with unbatched gates vs per-run (batched) gates, side by side.

The State-Net loss has optional parts behind ``lax.cond`` (the two B^2 sorts of the batch-relative tolerances, the
priors on each branch's own prediction), all off by default. Under a ``vmap`` over runs a ``cond`` on a per-run
predicate becomes a ``select`` that computes both branches, so every run of a wide update paid for the parts in
every gradient step; the trainer now passes the gates unbatched (``StateLearning.gates``: any run needs the part?).
Both programs are timed here on the same inputs: the default preset's State-Net and batch, R runs whose replays are
filled with random observations (the sorts' and convolutions' work does not depend on what the replay holds),
E gradient steps, compiled, run twice to warm up, then timed ``--repeats`` times alternating. The raw JSON goes to
``--out``; it also says how far the two programs' results are apart (float reassociation, and Adam's whole steps
on near-zero gradients: the same as between the per-run and the vmapped update).

    python experiments/cpu_state_gates_bench.py --runs 4 --steps 10 --conv slices
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from rsprior_jax import config as C  # noqa: E402
from rsprior_jax.drivers.measure import WARMUP_RUNS, device_info, versions  # noqa: E402
from rsprior_jax.networks import CONV_IMPLS  # noqa: E402
from rsprior_jax.rundir import atomic_write  # noqa: E402
from rsprior_jax.state_learning import vmap_over_runs  # noqa: E402
from rsprior_jax.train import init_args, make_train  # noqa: E402


def _random_replay(replay, capacity, seed=0):
    """`replay` with every slot written: random images, ranges, rewards, actions and flags of the leaves' dtypes."""
    rng = np.random.default_rng(seed)

    def fill(x):
        x = np.asarray(x)
        if x.dtype == np.uint8:
            return jnp.asarray(rng.integers(0, 256, x.shape, dtype=np.uint8))
        if x.dtype == bool:
            return jnp.asarray(rng.random(x.shape) < 0.05)
        if np.issubdtype(x.dtype, np.integer):
            return jnp.asarray(rng.integers(0, 3, x.shape).astype(x.dtype))
        return jnp.asarray((rng.random(x.shape) * 3.0).astype(x.dtype))

    return replay.replace(data=jax.tree_util.tree_map(fill, replay.data), count=jnp.full_like(replay.count, capacity))


def bench(runs: int, steps: int, conv: str, repeats: int) -> dict:
    cfg = C.preset("default", num_seeds=runs, state_update_steps=steps, conv_impl=conv)
    tr = make_train(cfg)
    state = tr.init(*init_args(cfg, C.hypers(), 0))
    args = (state.s_params, state.s_opt, _random_replay(state.replay, cfg.buffer_capacity), state.key, state.hypers)
    gate = tr.state_update_gates(state.hypers)
    fns = {"unbatched_gates": vmap_over_runs(tr.state_update, tr.state_update_gates),
           "batched_gates": jax.vmap(tr.state_update)}
    res, compiled, outs = {"gates": {k: bool(v) for k, v in gate.items()}}, {}, {}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        compiled[name] = jax.jit(fn).lower(*args).compile()
        res[name] = {"compile_s": time.perf_counter() - t0, "times_s": []}
        for _ in range(WARMUP_RUNS):
            outs[name] = jax.block_until_ready(compiled[name](*args))
    for _ in range(repeats):
        for name in fns:
            t0 = time.perf_counter()
            jax.block_until_ready(compiled[name](*args))
            res[name]["times_s"].append(time.perf_counter() - t0)
    for name in fns:
        res[name]["median_s"] = statistics.median(res[name]["times_s"])
    res["batched_over_unbatched"] = res["batched_gates"]["median_s"] / res["unbatched_gates"]["median_s"]
    leaves = lambda k, i: jax.tree_util.tree_leaves(outs[k][i])
    res["max_abs_diff"] = {
        part: max(float(jnp.max(jnp.abs(a - b)))
                  for a, b in zip(leaves("unbatched_gates", i), leaves("batched_gates", i)))
        for i, part in ((0, "params"), (2, "loss_terms"))}
    res["config"] = {"preset": "default", "num_seeds": runs, "state_update_steps": steps, "conv_impl": conv,
                     "state_batch_size": cfg.state_batch_size, "replay_transitions": cfg.num_envs * cfg.buffer_capacity,
                     "repeats": repeats, "warmup_runs": WARMUP_RUNS,
                     "statistic": "median over repeats, the two programs alternating"}
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=4, help="runs vmapped (default 4)")
    p.add_argument("--steps", type=int, default=10, help="gradient steps per timed update (default 10)")
    p.add_argument("--conv", default="slices", choices=CONV_IMPLS, help="conv_impl (default slices)")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per program (default 5)")
    p.add_argument("--out", default="results/bench_cpu_state_gates.json", help="raw JSON output path")
    args = p.parse_args(argv)
    if min(args.runs, args.steps, args.repeats) < 1:
        p.error("--runs, --steps and --repeats must be positive.")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        p.error(f"--out {args.out!r}: folder {out_dir!r} does not exist.")
    res = bench(args.runs, args.steps, args.conv, args.repeats)
    payload = {"what": "vmapped State-Net gradient steps, unbatched vs per-run gates of the loss's optional parts",
               "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "device": device_info(), "versions": versions(), **res}
    atomic_write(args.out, json.dumps(payload, indent=2))
    print(json.dumps({k: res[k] for k in ("batched_over_unbatched", "max_abs_diff")}))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
