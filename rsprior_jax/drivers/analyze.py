"""Command line: ``python -m rsprior_jax.analyze RUN_DIR [--episodes N] [--seed-index I] [--lights-off S,L]``.

Writes ``RUN_DIR/analysis/`` (see ``rsprior_jax.analysis.report``): ``analyze_run`` restores the
run, records greedy rollouts with the lights on and off (``acting.rollout``) and hands them to
``analysis.write_analysis``; the learning curves come from the run's episode log. Every bad
input ends in one sentence on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import acting, probe, rundir
from rsprior_jax.analysis import metrics
from rsprior_jax.analysis.report import DEFAULT_LIGHTS_OFF, check_arguments, write_analysis
from rsprior_jax.drivers.plots import learning_curves


def make_rollout(trainer, episodes: int) -> Callable:
    """A jitted ``(s_params [R], q_params [R], keys [R], dark_start, dark_steps) -> records [R, E, T, ...]``.

    One recorded greedy ``acting.rollout`` of `episodes` episodes per run (see its records).
    """
    def one(s_params, q_params, key, dark_start, dark_steps):
        q_fn = acting.network_q(trainer, s_params, q_params)
        _, records = acting.rollout(trainer.env, q_fn, key, episodes, dark=(dark_start, dark_steps), record=True)
        return records

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None, None)))


def collect(rollout: Callable, runs, key, dark: tuple[int, int] = (0, 0)) -> dict:
    """Run `rollout` (from ``make_rollout``) for every run of `runs`; numpy records [R, E, T, ...]."""
    R = jax.tree_util.tree_leaves(runs.q_params)[0].shape[0]
    records = rollout(runs.s_params, runs.q_params, jax.random.split(key, R), jnp.int32(dark[0]), jnp.int32(dark[1]))
    return jax.tree_util.tree_map(np.asarray, records)


def probe_states(trainer, runs, size: int) -> dict:
    """The arena's fixed probe set (``probe.probe_dataset``, the same for every run of the arena) through each
    run's State-Net -> ``analysis.write_analysis``'s ``probe``: state [R, P, n], truth [P, 6], target [P, 2],
    fingerprint (SHA-256 of the observations, poses and targets), size, probe_seed."""
    import hashlib

    data = probe.probe_dataset(trainer.env, size)
    args = tuple(jnp.asarray(a) for a in (data["camera"], data["lidar"], data["pose"], data["target"]))
    feats = jax.jit(jax.vmap(lambda p, cam, lid, pose, tgt: trainer.policy_features(
        p, {"camera": cam, "lidar": lid}, pose, tgt), in_axes=(0, None, None, None, None)))(runs.s_params, *args)
    digest = hashlib.sha256()
    for k in ("camera", "lidar", "pose", "target"):
        digest.update(np.ascontiguousarray(data[k]).tobytes())
    return {"state": np.asarray(feats), "truth": data["truth"], "target": data["target"],
            "fingerprint": digest.hexdigest(), "size": int(size), "probe_seed": probe.PROBE_SEED}


def _ridge_r2(states, truth, split):
    """Held-out R^2 of the ridge read-out on standardised states (``probe.standardised_r2``), host floats."""
    return np.asarray(probe.standardised_r2(np.asarray(states, np.float32), np.asarray(truth, np.float32), int(split)))


def analyze_run(run_dir: str, episodes: int = 32, seed_index: int = 0, lights_off: tuple[int, int] | None = None,
                knn_k: int = 5, variance_threshold: float = metrics.VARIANCE_THRESHOLD, tsne_points: int = 2000,
                rollout_seed: int = 0, out: str | None = None, log=print) -> dict:
    """Analyse a trained run folder; writes `out` (default ``run_dir/analysis``) and returns the key numbers.

    `episodes` greedy rollouts per run, lights-off window ``(first dark step, dark steps)``
    (default ``DEFAULT_LIGHTS_OFF``). Every metric is computed on each seed's own greedy
    rollouts and on the arena's fixed probe set of ``config.probe_size`` random-exploration
    observations (``probe_states``). The returned dict is ``analysis.write_analysis``'s.
    Bad arguments or a folder that is not a trained run raise ValueError (one sentence).
    """
    check_arguments(episodes, knn_k, variance_threshold, tsne_points)
    if not os.path.isdir(run_dir):
        raise ValueError(f"run folder {run_dir!r} does not exist.")
    trainer, runs, config, _, _ = rundir.load_run(run_dir)
    R, T = config.num_seeds, trainer.env.config.max_steps
    if not 0 <= seed_index < R:
        raise ValueError(f"seed index {seed_index} is out of range; the run has {R} seed(s): 0..{R - 1}.")
    dark_start, dark_steps = DEFAULT_LIGHTS_OFF if lights_off is None else lights_off
    integers = all(isinstance(v, (int, np.integer)) for v in (dark_start, dark_steps))
    if not (integers and dark_start >= 0 and dark_steps >= 1 and dark_start + dark_steps < T):
        raise ValueError(f"lights-off window {dark_start},{dark_steps} is invalid; it needs integers START >= 0, "
                         f"LENGTH >= 1 and START + LENGTH < the step limit {T}, so that the lights come back.")
    out = out or os.path.join(run_dir, "analysis")
    os.makedirs(out, exist_ok=True)

    log(f"greedy rollouts: {episodes} episodes x {R} seed(s), lights on and off ({dark_start},{dark_steps})")
    rollout = make_rollout(trainer, episodes)
    key = jax.random.PRNGKey(rollout_seed)
    lit = collect(rollout, runs, key)
    dark = collect(rollout, runs, key, (dark_start, dark_steps))
    env = trainer.env
    run = {"run_dir": run_dir, "env": config.env, "representation": config.representation,
           "control_period": env.control_period, "arena": env.spec, "reach_distance": env.config.reach_distance,
           "num_targets": env.num_targets}
    log(f"probe set: {config.probe_size} random-exploration observations of {config.env}")
    result = write_analysis(out, lit, dark, run, seed_index, dark_start, dark_steps, knn_k=knn_k,
                            variance_threshold=variance_threshold, tsne_points=tsne_points,
                            rollout_seed=rollout_seed, log=log, probe=probe_states(trainer, runs, config.probe_size),
                            r2_fn=_ridge_r2)
    learning_curves(*rundir.episode_log(runs), os.path.join(out, "learning_curves.png"),
                    title=f"{config.env}, {config.representation}, n={result['state_dim']}")
    return result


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
        r = analyze_run(args.run_dir, episodes=args.episodes, seed_index=args.seed_index,
                        lights_off=args.lights_off, knn_k=args.knn_k, variance_threshold=args.variance_threshold,
                        tsne_points=args.tsne_points, rollout_seed=args.rollout_seed, out=args.out)
    except (ValueError, TypeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        from rsprior_jax.__main__ import interrupted
        interrupted()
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
