"""The representation metrics of every run (seed), on one sample source, and their spread over seeds.

Two sources of (state, ground truth) samples are analysed for each trained run folder:

- **own rollouts** (``OWN``): the live steps of each seed's greedy rollouts
  (``rollouts.samples``). Each policy visits its own states, so two runs are scored on
  different poses: a good policy that drives straight to the target covers little of the arena.
- **probe set** (``PROBE``): the arena's fixed random-exploration observations
  (``rsprior_jax.probe.probe_dataset``), identical for every run, seed and representation of an
  arena; the run's State-Net maps them to states (``rollouts.probe_samples``). Scores on it
  compare representations on the same inputs.

For each seed of each source: the number of PCA components (``metrics.PCA_RULE``), the Pearson
r of every principal component with every ground-truth column, GTC (per column and mean),
KNN-MSE (pose columns), the held-out R^2 of a ridge read-out of each ground-truth column (the
``r2_fn`` given, e.g. ``probe.standardised_r2``; fitted on the first part of the samples:
the first half of the episodes for own rollouts, the first half of the shuffled probe set),
and the target separation (largest |r| of a kept component with the target's x or y; None
with one target). The spread over seeds (``spread``) is min / median / max, mean and std of
the finite per-seed values. A principal component's sign is arbitrary, so the spread of a
correlation is that of |r|; the signed per-seed values are kept beside it.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from rsprior_jax.analysis import metrics, rollouts

OWN, PROBE = "own_rollouts", "probe_set"
LABELS = {OWN: "own rollouts", PROBE: "probe set"}
TARGET_COLUMNS = ("target_x", "target_y")


def spread(values) -> dict:
    """Per-seed values (None / NaN kept as None) -> per_seed, n (finite), min, median, max, mean, std."""
    per_seed = [None if v is None or not np.isfinite(v) else float(v) for v in values]
    finite = np.array([v for v in per_seed if v is not None], np.float64)
    if not finite.size:
        return {"per_seed": per_seed, "n": 0, "min": None, "median": None, "max": None, "mean": None, "std": None}
    return {"per_seed": per_seed, "n": int(finite.size), "min": float(finite.min()),
            "median": float(np.median(finite)), "max": float(finite.max()), "mean": float(finite.mean()),
            "std": float(finite.std())}


def one_seed(states: np.ndarray, truth: np.ndarray, names, split: int | None, knn_k: int = 5,
             threshold: float = metrics.VARIANCE_THRESHOLD, r2_fn: Callable | None = None) -> dict:
    """Every metric of one seed's samples: states [N, n], truth [N, G] named `names`.

    split: rows [:split] fit the ridge read-out, [split:] score it (None or too few rows on
    either side: no R^2). Returns n_components, explained_variance_ratio [n], correlations
    {PCk: {name: r}} (all components), gtc {name: v}, gtc_mean, knn_mse, ridge_r2 {name: v}
    (empty without r2_fn), target_separation (None with no target column).
    """
    pca, k = metrics.fit_pca(states, threshold)
    if pca is None:
        ratios, corr = np.zeros(0), np.zeros((0, len(names)))
    else:
        ratios, corr = pca.explained_variance_ratio_, metrics.pearson(pca.transform(states), truth)
    gtc_per, gtc_mean = metrics.gtc(states, truth)
    r2 = {}
    if r2_fn is not None and split is not None and split >= 2 and len(states) - split >= 2:
        r2 = dict(zip(names, (float(v) for v in np.asarray(r2_fn(states, truth, split)))))
    target_cols = [i for i, n in enumerate(names) if n in TARGET_COLUMNS]
    separation = float(np.abs(corr[:k][:, target_cols]).max()) if target_cols and k else None
    return {"n_components": k, "explained_variance_ratio": ratios.tolist(),
            "correlations": {f"PC{i + 1}": dict(zip(names, map(float, corr[i]))) for i in range(len(ratios))},
            "gtc": dict(zip(names, map(float, gtc_per))), "gtc_mean": gtc_mean,
            "knn_mse": metrics.knn_mse(states, truth[:, :rollouts.POSE_COLUMNS], knn_k),
            "ridge_r2": r2, "target_separation": separation, "samples": int(len(states))}


def across_seeds(per_seed: list[dict], source: str) -> dict:
    """The spread over seeds of `one_seed` results (one per seed, in seed order).

    Correlations are summarised for the components some seed keeps (PC1 ... PC{max k}), as
    |r|, with the signed per-seed values in ``signed``.
    """
    names = list(dict.fromkeys(n for m in per_seed for n in m["gtc"]))
    max_k = max((m["n_components"] for m in per_seed), default=0)
    correlations = {}
    for i in range(max_k):
        pc = f"PC{i + 1}"
        correlations[pc] = {}
        for name in names:
            signed = [m["correlations"].get(pc, {}).get(name) for m in per_seed]
            correlations[pc][name] = {**spread([None if r is None else abs(r) for r in signed]),
                                      "signed": [None if r is None else float(r) for r in signed]}
    by_name = lambda field: {n: spread([m[field].get(n) for m in per_seed]) for n in names}
    return {"label": LABELS[source], "seeds": len(per_seed), "ground_truth": names,
            "samples": spread([m["samples"] for m in per_seed]),
            "n_components": spread([m["n_components"] for m in per_seed]),
            "gtc_mean": spread([m["gtc_mean"] for m in per_seed]),
            "knn_mse": spread([m["knn_mse"] for m in per_seed]),
            "target_separation": spread([m["target_separation"] for m in per_seed]),
            "gtc": by_name("gtc"), "ridge_r2": by_name("ridge_r2"), "correlations": correlations}


def analyse_source(samples_of: Callable[[int], tuple], runs: int, source: str, knn_k: int = 5,
                   threshold: float = metrics.VARIANCE_THRESHOLD, r2_fn: Callable | None = None
                   ) -> tuple[list[dict], dict]:
    """``samples_of(r) -> (states, truth, names, split)`` for r < runs -> (per-seed results, spread)."""
    per_seed = [one_seed(*samples_of(r), knn_k=knn_k, threshold=threshold, r2_fn=r2_fn) for r in range(runs)]
    return per_seed, across_seeds(per_seed, source)
