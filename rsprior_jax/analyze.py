"""Command line: ``python -m rsprior_jax.analyze RUN_DIR [--episodes N] [--seed-index I] [--lights-off S,L]``.

Writes ``RUN_DIR/analysis/`` (see ``rsprior_jax.analysis.report``). Every bad input ends
in one sentence on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys


def _window(text: str) -> tuple[int, int]:
    try:
        start, length = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must look like START,LENGTH (two integers, in steps)") from None
    return start, length


def _fmt(value) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rsprior_jax.analyze", description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a trained run folder (holds config.json and checkpoints/)")
    parser.add_argument("--episodes", type=int, default=32, help="greedy rollout episodes per seed")
    parser.add_argument("--seed-index", type=int, default=0,
                        help="the run (seed) whose states the PCA, t-SNE, correlations and trajectories show")
    parser.add_argument("--lights-off", type=_window, default=None, metavar="START,LENGTH",
                        help="dark window in steps (default 10,15: 2 s in, 3 s dark)")
    parser.add_argument("--knn-k", type=int, default=5, help="neighbours of KNN-MSE")
    parser.add_argument("--variance-threshold", type=float, default=0.95,
                        help="PCA rule: smallest k whose cumulative explained variance reaches this")
    parser.add_argument("--tsne-points", type=int, default=2000, help="states subsampled for t-SNE")
    parser.add_argument("--rollout-seed", type=int, default=0, help="random seed of the rollouts' starts")
    parser.add_argument("--out", default=None, help="output folder (default RUN_DIR/analysis)")
    args = parser.parse_args(argv)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        from rsprior_jax import enable_compile_cache
        enable_compile_cache()
        from rsprior_jax.analysis import analyze_run
        r = analyze_run(args.run_dir, episodes=args.episodes, seed_index=args.seed_index,
                        lights_off=args.lights_off, knn_k=args.knn_k, variance_threshold=args.variance_threshold,
                        tsne_points=args.tsne_points, rollout_seed=args.rollout_seed, out=args.out)
    except (ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rob, roll = r["robustness"], r["rollout"]
    print(f"analysis: {r['out']}")
    print(f"PCA components (seed {r['seed_index']}): {r['n_components']} of {r['state_dim']}; "
          f"GTC mean {r['gtc_mean']:.3f}; KNN-MSE {r['knn_mse']:.4f}")
    print(f"greedy rollouts: success {roll['success']['mean']:.3f} +- {roll['success']['std']:.3f}, "
          f"crash {roll['crash']['mean']:.3f} +- {roll['crash']['std']:.3f}")
    print(f"lights off {rob['dark_start_s']:.1f}-{rob['dark_start_s'] + rob['dark_seconds']:.1f} s: "
          f"crash while dark {_fmt(rob['crash_while_dark_mean'])}, "
          f"success after lights on {_fmt(rob['success_after_lights_on_mean'])} "
          f"(lights never off: success {_fmt(rob['lights_on_success_mean'])}, "
          f"crash {_fmt(rob['lights_on_crash_mean'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
