"""Representation metrics on host arrays: PCA rule, correlations, GTC, KNN-MSE.

- **Number of uncorrelated components** (PCA on the centred, unscaled states): the
  smallest k whose cumulative explained-variance ratio reaches ``VARIANCE_THRESHOLD``
  (0.95). PCA components are uncorrelated by construction; the rule counts how many of
  them carry the state's variation. Scaling is left out so that near-constant state
  dimensions (noise) do not count as much as the informative ones.
- **GTC** (ground-truth correlation, Raffin et al. 2018, S-RL Toolbox): for each
  ground-truth dimension g, ``max_j |pearson(g, s_j)|`` over the learned state
  dimensions j; reported per dimension and as the mean over dimensions. 1 is best.
- **KNN-MSE** (Lesort et al. 2017, S-RL Toolbox): for each sample i, its k nearest
  neighbours in the learned state space (itself excluded), ``mean_j ||g_i - g_j||^2`` of
  their ground truth; averaged over the samples. 0 is best.
"""

from __future__ import annotations

import numpy as np
from sklearn.decomposition import PCA
from sklearn.neighbors import NearestNeighbors

VARIANCE_THRESHOLD = 0.95
PCA_RULE = (f"smallest k whose cumulative explained-variance ratio of PCA on the centred (unscaled) "
            f"states is >= threshold (default {VARIANCE_THRESHOLD})")


def fit_pca(states: np.ndarray, threshold: float = VARIANCE_THRESHOLD) -> tuple[PCA | None, int]:
    """states [N, n] -> (fitted PCA with all components, number k of components by the rule).

    Constant states (no variance) give (None, 0).
    """
    states = np.asarray(states, np.float64)
    if not np.any(states.var(0) > 0):
        return None, 0
    pca = PCA().fit(states)
    cumulative = np.cumsum(pca.explained_variance_ratio_)
    # The small tolerance keeps an exact threshold (e.g. two equal components, 0.5) from
    # being missed by float round-off.
    k = int(np.searchsorted(cumulative, threshold - 1e-9) + 1)
    return pca, min(k, len(cumulative))


def pearson(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson correlation of every column of a [N, A] with every column of b [N, B] -> [A, B].

    A constant column correlates 0 with everything (it carries no information).
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = np.corrcoef(a, b, rowvar=False)[: a.shape[1], a.shape[1]:]
    return np.nan_to_num(corr, nan=0.0)


def gtc(states: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    """GTC: per ground-truth dimension [G] max |correlation| over the state dims, and its mean."""
    per_dim = np.abs(pearson(truth, states)).max(1)
    return per_dim, float(per_dim.mean())


def knn_mse(states: np.ndarray, truth: np.ndarray, k: int = 5) -> float:
    """KNN-MSE of states [N, n] against ground truth [N, G], k neighbours (capped at N - 1)."""
    k = min(k, len(states) - 1)
    if k < 1:
        raise ValueError(f"KNN-MSE needs at least 2 samples, got {len(states)}.")
    # kneighbors() without X excludes each point from its own neighbours, duplicates included.
    _, idx = NearestNeighbors(n_neighbors=k).fit(states).kneighbors()
    truth = np.asarray(truth, np.float64)
    return float(np.mean(np.sum((truth[idx] - truth[:, None]) ** 2, -1)))
