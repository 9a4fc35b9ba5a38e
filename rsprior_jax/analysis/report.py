"""``write_analysis``: what the analysis of a run's recorded rollouts writes into its folder.

    pca.json                 rule, explained-variance ratios, number of components (per seed too;
                             own rollouts, and the probe set under "probe_set")
    correlations.csv         own rollouts: Pearson r of each principal component with the ground truth
    correlations_probe.csv   the same on the arena's fixed probe set (with a probe set)
    correlations_seeds.csv   every seed, both sources ("own rollouts" / "probe set"), every component
    seeds.csv                per seed and source: components, GTC, KNN-MSE, ridge R^2, target separation
    metrics.json             GTC (per dimension, mean), KNN-MSE, rollout success/crash, per seed; and
                             "own_rollouts" / "probe_set": every metric's spread over seeds
                             (``seeds.across_seeds``), the probe set's fingerprint
    robustness.json          lights-off test (see ``robustness.summarize``)
    pca_variance.png         explained variance per component, cumulative, threshold (own rollouts)
    pca_variance_probe.png   the same on the probe set
    tsne_distance.png        t-SNE of the states coloured by true distance to the target
    tsne_heading_error.png   ... by true heading error (tsne_target.png too with several targets)
    robustness.png           x-y paths with the dark part marked

The figures and correlations.csv show one run (``seed_index``): each run learns its own
state space. Every metric is also computed for every run, on its own greedy rollouts and on
the arena's fixed probe set (``rsprior_jax.analysis.seeds``), with its spread over seeds.
Rolling out a trained run, its states of the probe set and its learning curves are the
driver's part (``rsprior_jax.drivers.analyze.analyze_run``).
"""

from __future__ import annotations

import csv
import json
import math
import os

import numpy as np
from sklearn.manifold import TSNE

from rsprior_jax.analysis import figures, metrics, robustness, rollouts, seeds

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
    """Per-seed values with their mean and std, min, median and max over seeds."""
    values = np.asarray(values)
    return {"per_seed": values.tolist(), "mean": float(values.mean()), "std": float(values.std()),
            "min": float(values.min()), "median": float(np.median(values)), "max": float(values.max())}


def _write_correlations(path, ratios, k, corr, components, truth_names):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["component", "explained_variance_ratio", "kept", *truth_names])
        for i, c in enumerate(components):
            w.writerow([c, f"{ratios[i]:.6f}", int(i < k), *(f"{r:.4f}" for r in corr[i])])


def _write_seed_tables(out, by_source: dict):
    """seeds.csv and correlations_seeds.csv: every seed's metrics of every source (``seeds.one_seed`` results)."""
    names = list(dict.fromkeys(n for per in by_source.values() for m in per for n in m["gtc"]))
    fmt = lambda v: "" if v is None else f"{v:.6g}"
    with open(os.path.join(out, "seeds.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "seed", "samples", "n_components", "gtc_mean", "knn_mse", "target_separation",
                    *(f"ridge_r2_{n}" for n in names), *(f"gtc_{n}" for n in names)])
        for source, per in by_source.items():
            for r, m in enumerate(per):
                w.writerow([seeds.LABELS[source], r, m["samples"], m["n_components"], fmt(m["gtc_mean"]),
                            fmt(m["knn_mse"]), fmt(m["target_separation"]),
                            *(fmt(m["ridge_r2"].get(n)) for n in names), *(fmt(m["gtc"].get(n)) for n in names)])
    with open(os.path.join(out, "correlations_seeds.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["source", "seed", "component", "explained_variance_ratio", "kept", *names])
        for source, per in by_source.items():
            for r, m in enumerate(per):
                for i, (pc, row) in enumerate(m["correlations"].items()):
                    w.writerow([seeds.LABELS[source], r, pc, f"{m['explained_variance_ratio'][i]:.6f}",
                                int(i < m["n_components"]), *(fmt(row.get(n)) for n in names)])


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
                   rollout_seed: int = 0, log=print, probe: dict | None = None, r2_fn=None) -> dict:
    """The analysis of recorded rollouts without (`lit`) and with (`dark`) the lights-off window, into `out`.

    ``run`` describes the run: run_dir, env, representation, control_period [s], arena (the
    env's ``ArenaSpec``, for the trajectories figure), reach_distance [m], num_targets. Returns
    n_components, explained_variance_ratio, gtc, gtc_mean, knn_mse, correlations {PC: {truth:
    r}}, rollout success/crash, per_seed statistics and the robustness numbers, and
    ``own_rollouts`` / ``probe_set``: every metric of every seed on each source with its spread
    over seeds (``seeds.across_seeds``).

    ``probe``: the arena's fixed probe set through every run's State-Net, ``state`` [R, P, n],
    ``truth`` [P, 6], ``target`` [P, 2] (``rollouts.probe_samples``), and what identifies the
    set (``fingerprint``, ``size``, ``probe_seed``: written as given); None leaves the probe set
    out. ``r2_fn(states [N, n], truth [N, G], split) -> [G]``: the ridge read-out's held-out
    R^2 (e.g. ``rsprior_jax.probe.standardised_r2``); None leaves R^2 out.
    """
    os.makedirs(out, exist_ok=True)
    R, episodes = lit["live"].shape[:2]
    own = lambda r: (*rollouts.samples(lit, r), rollouts.fit_split(lit, r))
    by_source, across = {}, {}
    by_source[seeds.OWN], across[seeds.OWN] = seeds.analyse_source(own, R, seeds.OWN, knn_k, variance_threshold,
                                                                   r2_fn)
    if probe is not None:
        by_source[seeds.PROBE], across[seeds.PROBE] = seeds.analyse_source(
            lambda r: rollouts.probe_samples(probe, r), R, seeds.PROBE, knn_k, variance_threshold, r2_fn)
        across[seeds.PROBE].update({k: probe[k] for k in ("fingerprint", "size", "probe_seed") if k in probe})
    _write_seed_tables(out, by_source)
    per_run = by_source[seeds.OWN]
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
                "n_components_per_seed": _stats([m["n_components"] for m in per_run]), "source": "own rollouts"}
    if probe is not None:
        p_states, p_truth, p_names, _ = rollouts.probe_samples(probe, seed_index)
        p_pca, p_k = metrics.fit_pca(p_states, variance_threshold)
        p_ratios = p_pca.explained_variance_ratio_ if p_pca is not None else np.zeros(0)
        p_corr = (metrics.pearson(p_pca.transform(p_states), p_truth) if p_pca is not None
                  else np.zeros((0, len(p_names))))
        pca_json["probe_set"] = {"source": "probe set", "samples": len(p_states), "n_components": p_k,
                                 "explained_variance_ratio": p_ratios, "cumulative": np.cumsum(p_ratios),
                                 "n_components_per_seed": _stats([m["n_components"] for m in by_source[seeds.PROBE]])}
        _write_correlations(os.path.join(out, "correlations_probe.csv"), p_ratios, p_k, p_corr,
                            [f"PC{i + 1}" for i in range(len(p_ratios))], p_names)
        if p_pca is not None:
            figures.pca_variance(os.path.join(out, "pca_variance_probe.png"), p_ratios, p_k, variance_threshold,
                                 title=f"{title}, probe set")
    _write_json(os.path.join(out, "pca.json"), pca_json)
    _write_correlations(os.path.join(out, "correlations.csv"), ratios, k, corr, components, truth_names)

    outcome = rollouts.outcomes(lit)
    metrics_json = {
        "run_dir": os.path.abspath(run["run_dir"]), "env": run["env"], "representation": run["representation"],
        "state_dim": states.shape[1], "seed_index": seed_index, "episodes_per_seed": episodes,
        "samples": len(states), "ground_truth": truth_names, "n_components": k,
        "gtc": chosen["gtc"], "gtc_mean": chosen["gtc_mean"],
        "knn_mse": chosen["knn_mse"], "knn_k": knn_k, "knn_ground_truth": truth_names[:rollouts.POSE_COLUMNS],
        "per_seed": {"n_components": _stats([m["n_components"] for m in per_run]),
                     "gtc_mean": _stats([m["gtc_mean"] for m in per_run]),
                     "knn_mse": _stats([m["knn_mse"] for m in per_run])},
        "rollout": {field: _stats(v) for field, v in outcome.items()},
        **across,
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
        figures.pca_variance(os.path.join(out, "pca_variance.png"), ratios, k, variance_threshold,
                             title=f"{title}, own rollouts")
        live = lit["live"][seed_index]
        targets = lit["target"][seed_index][live] if run["num_targets"] > 1 else None
        _tsne_figures(out, states, dict(zip(truth_names, truth.T)), targets, title, tsne_points, rollout_seed, log)
    return _json_safe({**metrics_json, "explained_variance_ratio": ratios,
                       "correlations": {c: dict(zip(truth_names, corr[i])) for i, c in enumerate(components)},
                       "robustness": rob, "out": out})
