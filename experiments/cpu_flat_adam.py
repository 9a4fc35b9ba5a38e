"""The optimiser over one flat vector (``optax.flatten``) against the per-leaf optimiser, side by side (CPU).

Both State-Net and Q-Net optimisers are ``clip_by_global_norm(10) -> adam``. Adam is elementwise, so run on the
concatenation of a tree's leaves it computes the same numbers as per leaf; the global norm is kept per leaf (its sum's
order unchanged) and only Adam is flattened. What changes is the program: one Adam over a vector instead of one per
leaf, fewer kernels per gradient step. This script trains the same runs with each form (``rsprior_jax.train._adam``
replaced while the trainer is built), checks that the final parameters and the episode logs are equal bit for bit,
counts the compiled chunk's fusions, and times the chunks of each training, the forms alternating.

    python experiments/cpu_flat_adam.py [--preset tiny] [--set num_seeds=4 ...] [--repeats 3] --out FILE
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import time

import jax
import numpy as np
import optax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from rsprior_jax import config as C  # noqa: E402
from rsprior_jax import train  # noqa: E402
from rsprior_jax.drivers.bench_state_update import tree_digest  # noqa: E402
from rsprior_jax.drivers.loop import budget_reached, run_chunks  # noqa: E402
from rsprior_jax.drivers.measure import versions  # noqa: E402
from rsprior_jax.schedule import chunk_limit  # noqa: E402

TREE = train._adam


def flat_adam(learning_rate):
    return optax.chain(optax.clip_by_global_norm(10.0), optax.flatten(optax.adam(learning_rate)))


FORMS = {"tree": TREE, "flat": flat_adam}


class Form:
    def __init__(self, name, cfg, seed):
        train._adam = FORMS[name]
        try:
            self.trainer = train.make_train(cfg)
        finally:
            train._adam = TREE
        self.name, self.cfg, self.seed = name, cfg, seed
        t = time.perf_counter()
        self.compiled = self.trainer.chunk.lower(self.init()).compile()
        self.compile_s = time.perf_counter() - t
        text = self.compiled.as_text()
        self.fusions = len(re.findall(r"^\s*\S+ = \S+ fusion\(", text, re.M))
        self.instructions = len(re.findall(r"^\s*\S+ = ", text, re.M))
        self.times, self.digests = [], []

    def init(self):
        return self.trainer.init(*train.init_args(self.cfg, C.hypers(), self.seed))

    def train_once(self):
        runs, secs = jax.block_until_ready(self.init()), []
        res = run_chunks(self.compiled, runs, lambda i, r, m, s: secs.append(s), signals=False,
                         done=budget_reached(self.cfg.episodes),
                         limit=chunk_limit(self.cfg, self.trainer.env.config.max_steps))
        runs = res.runs
        self.times.append(sum(secs))
        parts = {"s_params": runs.s_params, "q_params": runs.q_params, "log": runs.episode_log}
        self.digests.append({**{k: tree_digest(v)[:16] for k, v in parts.items()},
                             "episodes": int(np.asarray(runs.episodes).sum())})


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--set", nargs="*", default=[], help="config fields NAME=VALUE")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    overrides = {}
    for item in args.set:
        k, v = item.split("=", 1)
        overrides[k] = type(getattr(C.PRESETS[args.preset], k))(v)
    cfg = C.preset(args.preset, **overrides)
    forms = [Form(n, cfg, args.seed) for n in FORMS]
    for f in forms:
        print(f"{f.name}: compiled in {f.compile_s:.1f} s, {f.fusions} fusions, {f.instructions} instructions",
              flush=True)
    for f in forms:  # warm-up
        f.train_once()
    for _ in range(args.repeats):
        for f in forms:
            f.train_once()
            print(f"{f.name}: {f.times[-1]:.2f} s", flush=True)
    out = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "device": str(jax.devices()[0].device_kind),
           "cpus": os.cpu_count(), "versions": versions(), "preset": args.preset, "overrides": overrides,
           "forms": {f.name: {"compile_s": f.compile_s, "fusions": f.fusions, "instructions": f.instructions,
                              "times_s": f.times[1:], "median_s": statistics.median(f.times[1:]),
                              "digests": f.digests} for f in forms}}
    ref = forms[0].digests[0]
    out["bit_identical"] = all(d == ref for f in forms for d in f.digests)
    out["flat_over_tree_time"] = out["forms"]["flat"]["median_s"] / out["forms"]["tree"]["median_s"]
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    print(json.dumps({k: out[k] for k in ("bit_identical", "flat_over_tree_time")}),
          {f.name: (f.fusions, f.digests[0]) for f in forms})


if __name__ == "__main__":
    main()
