"""Command line: ``python -m rsprior_jax train --env env3 [--preset tiny] [--seeds N] [--out DIR]``.

``python -m rsprior_jax export RUN_DIR OUT_FILE [--seed-index I]`` writes one run's policy file.

Every bad input ends in one sentence on stderr and exit status 2, a refused folder in one
sentence and exit status 1, never a traceback; a stop (SIGINT/SIGTERM) before training began
exits with status 130, after a checkpoint with 0.
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys


def _train_parser(sub):
    p = sub.add_parser("train", help="train State-Net + DDQN runs into a run folder")
    p.add_argument("--env", default="env1",
                   help="registered arena name (see `python -m rsprior_jax envs`) or path of an arena MJCF")
    p.add_argument("--preset", default="default", help="config preset: default (GPU) or tiny (CPU, minutes)")
    p.add_argument("--seeds", type=int, default=None, help="independent runs trained at once")
    p.add_argument("--seed", type=int, default=0, help="base random seed")
    p.add_argument("--episodes", type=int, default=None, help="episode budget per run")
    p.add_argument("--out", default=None, help="run folder (default runs/ENV/TIME)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR from its last checkpoint")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty run folder")
    p.add_argument("--set", nargs="*", metavar="NAME=VALUE",
                   help="static config fields, e.g. state_dim=3 representation=true_pose")
    p.add_argument("--env-set", nargs="*", metavar="NAME=VALUE", help="env options, e.g. n_beams=40 reward=orientation")
    p.add_argument("--hyper", nargs="*", metavar="NAME=VALUE",
                   help="dynamic hyperparameters, e.g. lr_q=3e-4 w_causality=5")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--max-chunks", type=int, default=None, help=argparse.SUPPRESS)


def _cmd_train(args):
    from rsprior_jax import options as O
    from rsprior_jax.drivers import runner

    if args.resume:
        summary = runner.train(None, None, args.resume, resume=True, progress=not args.no_progress,
                               max_chunks=args.max_chunks)
        return _report(summary, args.resume)
    fields = O.parse_pairs(args.set, "--set")
    fields.update({k: v for k, v in (("num_seeds", args.seeds), ("episodes", args.episodes)) if v is not None})
    cfg, hypers = O.build(args.preset, env=args.env, set=fields, env_set=args.env_set, hyper=args.hyper)
    out = args.out or os.path.join("runs", os.path.basename(args.env).removesuffix(".xml"),
                                   datetime.datetime.now().strftime("%Y%m%d-%H%M%S"))
    summary = runner.train(cfg, hypers, out, seed=args.seed, overwrite=args.overwrite,
                           progress=not args.no_progress, max_chunks=args.max_chunks)
    return _report(summary, out)


def _export_parser(sub):
    p = sub.add_parser("export", help="write one trained run's State-Net + Q-Net to a portable policy file")
    p.add_argument("run_dir", help="run folder written by `train`")
    p.add_argument("out_file", help="policy file to write (.npz; load it with rsprior_jax.policy.load)")
    p.add_argument("--seed-index", type=int, default=0, help="which of the folder's seeds to export (default 0)")


def _cmd_export(args):
    from rsprior_jax.drivers import export

    meta = export.export(args.run_dir, args.out_file, args.seed_index)
    print(f"wrote {args.out_file}: {meta['representation']} policy ({meta['modality']}, "
          f"state_dim {meta['state_dim']}) of seed index {meta['seed_index']} after {meta['episodes_trained']} "
          f"episodes in {meta['env']}")
    return 0


def _report(summary, out):
    if summary.get("stopped"):
        return 0 if summary.get("chunk") else 130  # chunk 0: stopped before anything was trained
    print(f"run folder: {out}")
    print(f"last 100 episodes: success {summary['last_success_mean']:.3f} +- {summary['last_success_std']:.3f}, "
          f"crash {summary['last_crash_mean']:.3f} +- {summary['last_crash_std']:.3f}; "
          f"greedy eval: success {summary['eval_success_mean']:.3f}, crash {summary['eval_crash_mean']:.3f}")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m rsprior_jax", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _train_parser(sub)
    _export_parser(sub)
    sub.add_parser("envs", help="list the registered arenas")
    args = parser.parse_args(argv)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        from rsprior_jax import enable_compile_cache
        enable_compile_cache()
        if args.command == "envs":
            from rsprior_jax import envs
            print("\n".join(envs.names()))
            return 0
        if args.command == "export":
            return _cmd_export(args)
        return _cmd_train(args)
    except (ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # a signal before the trainer took SIGINT over (imports, assembly, export)
        interrupted()
    except Exception as e:
        from rsprior_jax.rundir import TrainingError
        if isinstance(e, TrainingError):
            print(f"error: {e}", file=sys.stderr)
            return 1
        raise


def interrupted():
    """One line and exit status 130, without the interpreter's teardown (compiler threads may still run)."""
    print("stopped by SIGINT.", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(130)


def finish(code) -> None:
    """Exit with `code` (``sys.exit``'s meaning of it) as the interpreter would, less its teardown.

    First what the interpreter's exit does, in its order and by its own functions: the threads that are not daemons
    are joined once the thread pools are told to stop (``threading._shutdown``: a compile ahead that is still writing
    the compile cache ends its write), then the exit handlers run (logging's, ``jax.distributed``'s, ...); the streams
    are flushed. Then ``os._exit`` skips freeing the process's objects and the device client one by one, which took
    about 0.7 s of a tiny sweep's process on a CPU (BENCHMARKS.md, the section on the process's end).
    """
    import atexit
    import threading

    status = 0 if code is None else code if isinstance(code, int) else 1
    if not isinstance(code, (int, type(None))):
        print(code, file=sys.stderr)
    try:
        threading._shutdown()
        atexit._run_exitfuncs()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


if __name__ == "__main__":
    finish(main())
