"""Analysis of learned states on host arrays (NumPy, scikit-learn, matplotlib).

It reads recorded rollouts and writes numbers and figures; it never imports the training
program or the drivers (``rsprior_jax.drivers.analyze.analyze_run`` rolls a trained run out
and calls ``write_analysis``).
"""

from rsprior_jax.analysis.metrics import PCA_RULE, VARIANCE_THRESHOLD, fit_pca, gtc, knn_mse, pearson
from rsprior_jax.analysis.report import representation_metrics, write_analysis

__all__ = ["write_analysis", "representation_metrics", "fit_pca", "gtc", "knn_mse", "pearson", "PCA_RULE",
           "VARIANCE_THRESHOLD"]
