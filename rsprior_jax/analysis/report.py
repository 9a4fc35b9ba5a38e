"""``write_analysis``: what the analysis of a run's recorded rollouts writes into its folder.

    pca.json                 rule, explained-variance ratios, number of components (per seed too)
    correlations.csv         Pearson r of each principal component with the ground truth
    metrics.json             GTC (per dimension, mean), KNN-MSE, rollout success/crash, per seed
    robustness.json          lights-off test (see ``robustness.summarize``)
    pca_variance.png         explained variance per component, cumulative, threshold
    tsne_distance.png        t-SNE of the states coloured by true distance to the target
    tsne_heading_error.png   ... by true heading error (tsne_target.png too with several targets)
    robustness.png           x-y paths with the dark part marked

The detailed representation analysis (PCA, correlations, t-SNE, GTC, KNN-MSE) is of one
run (``seed_index``): each run learns its own state space. GTC, KNN-MSE and the number of
components are also given for every run, with mean and std. Rolling out a trained run and
its learning curves are the driver's part (``rsprior_jax.drivers.analyze.analyze_run``).
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np
from sklearn.manifold import TSNE

from rsprior_jax.analysis import figures, metrics, robustness, rollouts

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


def check_arguments(episodes, knn_k, threshold, tsne_points):
    """One sentence (ValueError) for an analysis argument out of range."""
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


def write_analysis(out: str, lit: dict, dark: dict, run: dict, seed_index: int, dark_start: int, dark_steps: int,
                   knn_k: int = 5, variance_threshold: float = metrics.VARIANCE_THRESHOLD, tsne_points: int = 2000,
                   rollout_seed: int = 0, log=print) -> dict:
    """The analysis of recorded rollouts without (`lit`) and with (`dark`) the lights-off window, into `out`.

    ``run`` describes the run: run_dir, env, representation, control_period [s], arena (the
    env's ``ArenaSpec``, for the trajectories figure), reach_distance [m], num_targets. Returns
    n_components, explained_variance_ratio, gtc, gtc_mean, knn_mse, correlations {PC: {truth:
    r}}, rollout success/crash, per_seed statistics and the robustness numbers.
    """
    os.makedirs(out, exist_ok=True)
    R, episodes = lit["live"].shape[:2]
    per_run = [representation_metrics(*rollouts.samples(lit, r)[:2], knn_k, variance_threshold) for r in range(R)]
    states, truth, truth_names = rollouts.samples(lit, seed_index)
    chosen = per_run[seed_index]
    title = f"{run['env']}, {run['representation']}, n={states.shape[1]}"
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
        "run_dir": os.path.abspath(run["run_dir"]), "env": run["env"], "representation": run["representation"],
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
    rob["dark_start_s"] = dark_start * run["control_period"]
    rob["dark_seconds"] = dark_steps * run["control_period"]
    _write_json(os.path.join(out, "robustness.json"), rob)
    tested = np.flatnonzero(dark["live"][seed_index, :, dark_start])[:6]
    figures.lights_off_trajectories(
        os.path.join(out, "robustness.png"), run["arena"], run["reach_distance"], lit, dark,
        seed_index, tested, title=f"{title}: lights off {rob['dark_start_s']:.1f}-"
                                  f"{rob['dark_start_s'] + rob['dark_seconds']:.1f} s (seed {seed_index})")

    if pca is None:
        log("the states are constant over the rollouts: no PCA or t-SNE figures")
    else:
        figures.pca_variance(os.path.join(out, "pca_variance.png"), ratios, k, variance_threshold, title=title)
        live = lit["live"][seed_index]
        targets = lit["target"][seed_index][live] if run["num_targets"] > 1 else None
        _tsne_figures(out, states, dict(zip(truth_names, truth.T)), targets, title, tsne_points, rollout_seed, log)
    return _json_safe({**metrics_json, "explained_variance_ratio": ratios,
                       "correlations": {c: dict(zip(truth_names, corr[i])) for i, c in enumerate(components)},
                       "robustness": rob, "out": out})
