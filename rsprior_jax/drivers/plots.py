"""Figures of runs and studies from host arrays (matplotlib, Agg backend): learning curves, comparisons.

Learning curves are the mean over seeds per window of episodes with a 95% stratified-bootstrap band
over seeds (``stats.curve_band``), computed from the episode log arrays, never read back from a CSV."""

from __future__ import annotations

import numpy as np


def rolling(x, window):
    """Trailing mean over up to `window` values, same length as x."""
    c = np.cumsum(np.insert(np.asarray(x, float), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def preload() -> None:
    """Import what the end of a run or a sweep needs, rliable and matplotlib's Agg backend (about 4 s on a CPU), now:
    a driver calls it in a thread while the device trains."""
    from rsprior_jax import stats

    stats.preload()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


CURVE_WINDOW = 50  # episodes per point of a learning curve (the bootstrap band is per window)
FIELDS = (("reached", "success rate"), ("crashed", "crash ratio"), ("return", "return"))


def per_episode(log: dict, n, field: str) -> np.ndarray:
    """[R, max(n)] one episode-log field per seed, NaN after a seed's last completed episode."""
    n = np.asarray(n, int)
    out = np.full((len(n), int(n.max()) if len(n) else 0), np.nan)
    for s in range(len(n)):
        out[s, :n[s]] = np.asarray(log[field][s][:n[s]], float)
    return out


def _plot_runs(axes, log, n, label, window, alpha):
    """Success, crash and return of one run folder's seeds on `axes`: the mean over seeds per `window`
    episodes with its 95% stratified-bootstrap band over seeds (``stats.curve_band``), over the episodes
    every seed has completed."""
    from rsprior_jax import stats

    for ax, (field, _) in zip(axes, FIELDS):
        curves = per_episode(log, n, field)[:, :int(np.min(n))]  # the episodes every seed has
        mean, lo, hi = stats.curve_band(curves, window)
        x = stats.window_centers(curves.shape[1], window) + 1  # episodes counted from 1
        (line,) = ax.plot(x, mean, marker="." if len(x) < 30 else None, label=label)
        ax.fill_between(x, lo, hi, alpha=alpha, color=line.get_color(), linewidth=0)


def _label_axes(axes, window):
    for ax, (_, label) in zip(axes, FIELDS):
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{label} (per {window} episodes)")
        ax.grid(alpha=0.3)


def learning_curves(log: dict, n, png, title="", window=CURVE_WINDOW):
    """Success rate, crash ratio and return vs episode: mean over seeds per `window` episodes, 95% bootstrap band.

    ``log``: episode log {field: [R, episodes]} (``rundir.episode_log``); ``n`` [R]: episodes done per seed.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    if len(n) and int(np.min(n)) > 0:
        _plot_runs(axes, log, n, f"mean of {len(n)} seeds, 95% bootstrap band", window, 0.25)
        axes[0].legend(fontsize=8)
    _label_axes(axes, window)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def compare_curves(groups: dict, png, title="", window=CURVE_WINDOW):
    """Several runs' learning curves on shared axes: {label: (episode log, episodes per seed)} -> success,
    crash, return per `window` episodes, mean over each run's seeds with a 95% bootstrap band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for label, (log, n) in groups.items():
        if len(n) and int(np.min(n)) > 0:
            _plot_runs(axes, log, n, f"{label} ({len(n)} seeds)", window, 0.15)
    _label_axes(axes, window)
    axes[1].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def errorbar_plot(xs, means, stds, png, xlabel, ylabel, title="", log_x=False):
    """One quantity vs a study's parameter, mean +- std over seeds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.errorbar(xs, means, yerr=stds, marker="o", capsize=4)
    if log_x:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
