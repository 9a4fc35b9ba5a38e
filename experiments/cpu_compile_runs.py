"""Lower and compile time of the default preset's training chunk against the number of vmapped runs.

The chunk is lowered on ``jax.eval_shape`` of the trainer's init (nothing is trained) and compiled,
once per entry of ``--runs``, in one process and without the persistent compile cache, so every
compile is a cold one. Repeating a size (the default ``1,10,1``) shows whether the order matters. ``--set``:
static config fields over the preset's (e.g. the State-Net updates of before 2026-12-22,
``state_update_mode=map conv_impl=lax``).

    python experiments/cpu_compile_runs.py --out results/bench_cpu_compile_runs.json
"""

import argparse
import json
import time

import jax

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.drivers.measure import positive_ints, versions
from rsprior_jax.rundir import atomic_write
from rsprior_jax.train import init_args, make_train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=positive_ints("--runs", "1,10,1"), default=(1, 10, 1),
                   help="comma-separated numbers of vmapped runs (default 1,10,1)")
    p.add_argument("--preset", default="default", choices=sorted(C.PRESETS), help="training preset (default default)")
    p.add_argument("--set", nargs="*", metavar="NAME=VALUE", default=[], help="static config fields")
    p.add_argument("--out", required=True, help="JSON file, written after every size")
    args = p.parse_args()
    try:  # a bad field or value: one sentence, before anything is compiled
        base, _ = O.build(args.preset, set=args.set)
    except ValueError as e:
        raise SystemExit(f"error: {e}")
    fields = O.parse_pairs(args.set, "--set")
    report = {"what": f"lower and compile of the {args.preset} preset's training chunk (on jax.eval_shape of init) "
                      "per number of vmapped runs, one process, no persistent compile cache",
              "device": jax.devices()[0].device_kind, "versions": versions(), "set": fields, "results": []}
    for runs in args.runs:
        config = base.replace(num_seeds=runs)
        t = time.perf_counter()
        trainer = make_train(config)
        make_s = time.perf_counter() - t
        shapes = jax.eval_shape(trainer.init, *init_args(config, C.hypers(), 0))
        t = time.perf_counter()
        lowered = trainer.chunk.lower(shapes)
        lower_s = time.perf_counter() - t
        t = time.perf_counter()
        lowered.compile()
        compile_s = time.perf_counter() - t
        report["results"].append({"num_runs": runs, "make_s": make_s, "lower_s": lower_s, "compile_s": compile_s})
        print(f"{runs:>4} runs: lower {lower_s:5.1f} s, compile {compile_s:5.1f} s", flush=True)
        atomic_write(args.out, json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
