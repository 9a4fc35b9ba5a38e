"""Host-side analysis of trained runs (NumPy, scikit-learn, matplotlib); never imported by training.

>>> from rsprior_jax.analysis import analyze_run
>>> numbers = analyze_run("runs/env1/20250101-120000", episodes=32)
>>> numbers["n_components"], numbers["gtc_mean"], numbers["knn_mse"], numbers["robustness"]["crash_while_dark_mean"]
"""

from rsprior_jax.analysis.metrics import PCA_RULE, VARIANCE_THRESHOLD, fit_pca, gtc, knn_mse, pearson
from rsprior_jax.analysis.report import DEFAULT_LIGHTS_OFF, analyze_run, representation_metrics

__all__ = ["analyze_run", "representation_metrics", "fit_pca", "gtc", "knn_mse", "pearson", "PCA_RULE",
           "VARIANCE_THRESHOLD", "DEFAULT_LIGHTS_OFF"]
