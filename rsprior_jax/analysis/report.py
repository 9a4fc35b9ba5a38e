"""``analyze_run``: everything the analysis writes into ``RUN_DIR/analysis/``.

    pca.json                 rule, explained-variance ratios, number of components (per seed too)
    correlations.csv         Pearson r of each principal component with the ground truth
    metrics.json             GTC (per dimension, mean), KNN-MSE, rollout success/crash, per seed
    robustness.json          lights-off test (see ``robustness.summarize``)
    pca_variance.png         explained variance per component, cumulative, threshold
    tsne_distance.png        t-SNE of the states coloured by true distance to the target
    tsne_heading_error.png   ... by true heading error (tsne_target.png too with several targets)
    learning_curves.png      success, crash ratio, return vs episode, mean +- std over seeds
    robustness.png           x-y paths with the dark part marked

The detailed representation analysis (PCA, correlations, t-SNE, GTC, KNN-MSE) is of one
run (``seed_index``): each run learns its own state space. GTC, KNN-MSE and the number of
components are also given for every run, with mean and std.
"""

from __future__ import annotations

import csv
import json
import math
import os

import jax
import numpy as np
from sklearn.manifold import TSNE

from rsprior_jax import runner
from rsprior_jax.analysis import figures, metrics, robustness, rollouts
from rsprior_jax.plots import learning_curves

DEFAULT_LIGHTS_OFF = (10, 15)
"""(first dark step, dark steps): 2 s into the episode, dark for 3 s at the 0.2 s control period."""


def _json_safe(obj):
    """NaN/inf -> None, numpy -> Python, recursively (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def _write_json(path, payload):
    with open(path, "w") as f:
        json.dump(_json_safe(payload), f, indent=2, allow_nan=False)


def _stats(values) -> dict:
    """Per-seed values with their mean and std over seeds."""
    values = np.asarray(values)
    return {"per_seed": values.tolist(), "mean": float(values.mean()), "std": float(values.std())}


def representation_metrics(states: np.ndarray, truth: np.ndarray, knn_k: int = 5,
                           threshold: float = metrics.VARIANCE_THRESHOLD) -> dict:
    """Number of PCA components (by the rule), GTC per ground-truth column and mean, KNN-MSE."""
    _, k = metrics.fit_pca(states, threshold)
    per_dim, mean = metrics.gtc(states, truth)
    return {"n_components": k, "gtc": per_dim, "gtc_mean": mean,
            "knn_mse": metrics.knn_mse(states, truth[:, :rollouts.POSE_COLUMNS], knn_k)}


def _check(episodes, knn_k, threshold, tsne_points):
    for name, value, low in (("episodes", episodes, 2), ("knn_k", knn_k, 1), ("tsne_points", tsne_points, 5)):
        if not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}={value!r} is invalid; it must be an integer >= {low}.")
    if not 0 < threshold <= 1:
        raise ValueError(f"variance threshold {threshold!r} is invalid; it must lie in (0, 1].")


def _tsne_figures(out, states, truth: dict, targets, title, points, seed, log):
    """t-SNE of up to `points` states, coloured by true distance, heading error (and target)."""
    pick = np.random.default_rng(seed).permutation(len(states))[:points]
    log(f"t-SNE of {len(pick)} states")
    tsne = TSNE(perplexity=min(30.0, (len(pick) - 1) / 3), init="pca", random_state=seed)
    embedding = tsne.fit_transform(states[pick])
    title = f"t-SNE of the states ({title})"
    figures.tsne(os.path.join(out, "tsne_distance.png"), embedding, truth["distance"][pick],
                 "true distance to target [m]", title)
    figures.tsne(os.path.join(out, "tsne_heading_error.png"), embedding, truth["heading_error"][pick],
                 "true heading error [rad]", title, cmap="twilight")
    if targets is not None:
        seen, target_id = np.unique(targets[pick], axis=0, return_inverse=True)
        figures.tsne_groups(os.path.join(out, "tsne_target.png"), embedding, target_id.ravel(),
                            [f"target ({x:.2f}, {y:.2f})" for x, y in seen], title)


def analyze_run(run_dir: str, episodes: int = 32, seed_index: int = 0, lights_off: tuple[int, int] | None = None,
                knn_k: int = 5, variance_threshold: float = metrics.VARIANCE_THRESHOLD, tsne_points: int = 2000,
                rollout_seed: int = 0, out: str | None = None, log=print) -> dict:
    """Analyse a trained run folder; writes `out` (default ``run_dir/analysis``) and returns the key numbers.

    `episodes` greedy rollouts per run, lights-off window ``(first dark step, dark steps)``
    (default ``DEFAULT_LIGHTS_OFF``). The returned dict holds n_components,
    explained_variance_ratio, gtc, gtc_mean, knn_mse, correlations {PC: {truth: r}},
    rollout success/crash, per_seed statistics and the robustness numbers.
    Bad arguments or a folder that is not a trained run raise ValueError (one sentence).
    """
    _check(episodes, knn_k, variance_threshold, tsne_points)
    if not os.path.isdir(run_dir):
        raise ValueError(f"run folder {run_dir!r} does not exist.")
    trainer, runs, config, _, _ = runner.load_run(run_dir)
    R, T = config.num_seeds, trainer.env.config.max_steps
    if not 0 <= seed_index < R:
        raise ValueError(f"seed index {seed_index} is out of range; the run has {R} seed(s): 0..{R - 1}.")
    dark_start, dark_steps = DEFAULT_LIGHTS_OFF if lights_off is None else lights_off
    integers = all(isinstance(v, (int, np.integer)) for v in (dark_start, dark_steps))
    if not (integers and dark_start >= 0 and dark_steps >= 1 and dark_start + dark_steps < T):
        raise ValueError(f"lights-off window {dark_start},{dark_steps} is invalid; it needs integers START >= 0, LENGTH >= 1 "
                         f"and START + LENGTH < the step limit {T}, so that the lights come back.")
    out = out or os.path.join(run_dir, "analysis")
    os.makedirs(out, exist_ok=True)

    log(f"greedy rollouts: {episodes} episodes x {R} seed(s), lights on and off ({dark_start},{dark_steps})")
    rollout = rollouts.make_rollout(trainer, episodes)
    key = jax.random.PRNGKey(rollout_seed)
    lit = rollouts.collect(rollout, runs, key)
    dark = rollouts.collect(rollout, runs, key, (dark_start, dark_steps))

    per_run = [representation_metrics(*rollouts.samples(lit, r)[:2], knn_k, variance_threshold) for r in range(R)]
    states, truth, truth_names = rollouts.samples(lit, seed_index)
    chosen = per_run[seed_index]
    title = f"{config.env}, {config.representation}, n={states.shape[1]}"
    pca, k = metrics.fit_pca(states, variance_threshold)
    ratios = pca.explained_variance_ratio_ if pca is not None else np.zeros(0)
    corr = metrics.pearson(pca.transform(states), truth) if pca is not None else np.zeros((0, len(truth_names)))
    components = [f"PC{i + 1}" for i in range(len(ratios))]

    pca_json = {"rule": metrics.PCA_RULE, "threshold": variance_threshold, "seed_index": seed_index,
                "samples": len(states), "state_dim": states.shape[1], "n_components": k,
                "explained_variance_ratio": ratios, "cumulative": np.cumsum(ratios),
                "n_components_per_seed": _stats([m["n_components"] for m in per_run])}
    _write_json(os.path.join(out, "pca.json"), pca_json)
    with open(os.path.join(out, "correlations.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["component", "explained_variance_ratio", "kept", *truth_names])
        for i, c in enumerate(components):
            w.writerow([c, f"{ratios[i]:.6f}", int(i < k), *(f"{r:.4f}" for r in corr[i])])

    outcome = rollouts.outcomes(lit)
    metrics_json = {
        "run_dir": os.path.abspath(run_dir), "env": config.env, "representation": config.representation,
        "state_dim": states.shape[1], "seed_index": seed_index, "episodes_per_seed": episodes,
        "samples": len(states), "ground_truth": truth_names, "n_components": k,
        "gtc": dict(zip(truth_names, chosen["gtc"])), "gtc_mean": chosen["gtc_mean"],
        "knn_mse": chosen["knn_mse"], "knn_k": knn_k, "knn_ground_truth": truth_names[:rollouts.POSE_COLUMNS],
        "per_seed": {"n_components": _stats([m["n_components"] for m in per_run]),
                     "gtc_mean": _stats([m["gtc_mean"] for m in per_run]),
                     "knn_mse": _stats([m["knn_mse"] for m in per_run])},
        "rollout": {field: _stats(v) for field, v in outcome.items()},
    }
    _write_json(os.path.join(out, "metrics.json"), metrics_json)

    rob = robustness.summarize(lit, dark, dark_start, dark_steps)
    rob["dark_start_s"] = dark_start * trainer.env.control_period
    rob["dark_seconds"] = dark_steps * trainer.env.control_period
    _write_json(os.path.join(out, "robustness.json"), rob)
    tested = np.flatnonzero(dark["live"][seed_index, :, dark_start])[:6]
    figures.lights_off_trajectories(
        os.path.join(out, "robustness.png"), trainer.env.spec, trainer.env.config.reach_distance, lit, dark,
        seed_index, tested, title=f"{title}: lights off {rob['dark_start_s']:.1f}-"
                                  f"{rob['dark_start_s'] + rob['dark_seconds']:.1f} s (seed {seed_index})")

    if pca is None:
        log("the states are constant over the rollouts: no PCA or t-SNE figures")
    else:
        figures.pca_variance(os.path.join(out, "pca_variance.png"), ratios, k, variance_threshold, title=title)
        live = lit["live"][seed_index]
        targets = lit["target"][seed_index][live] if trainer.env.num_targets > 1 else None
        _tsne_figures(out, states, dict(zip(truth_names, truth.T)), targets, title, tsne_points, rollout_seed, log)
    episodes_csv = os.path.join(run_dir, "episodes.csv")
    if os.path.isfile(episodes_csv):
        learning_curves(episodes_csv, os.path.join(out, "learning_curves.png"), title=title)

    return _json_safe({**metrics_json, "explained_variance_ratio": ratios,
                       "correlations": {c: dict(zip(truth_names, corr[i])) for i, c in enumerate(components)},
                       "robustness": rob, "out": out})
