"""Figures of runs and studies from host arrays (matplotlib, Agg backend): learning curves, comparisons."""

from __future__ import annotations

import numpy as np


def rolling(x, window):
    """Trailing mean over up to `window` values, same length as x."""
    c = np.cumsum(np.insert(np.asarray(x, float), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def _seed_curves(log: dict, n, field: str, window: int) -> np.ndarray:
    """[R, min(n)] rolling means of one episode-log field, each seed's first min(n) episodes."""
    k = int(np.min(n))
    return np.stack([rolling(np.asarray(log[field][s][:k], float), window) for s in range(len(n))])


def _plot_runs(axes, log, n, label, window, alpha):
    """Success, crash and return curves of one run folder's seeds on `axes`, mean +- std over seeds."""
    for ax, field in zip(axes, ("reached", "crashed", "return")):
        curves = _seed_curves(log, n, field, window)
        mean, std = curves.mean(0), curves.std(0)
        x = np.arange(1, curves.shape[1] + 1)
        (line,) = ax.plot(x, mean, label=label)
        ax.fill_between(x, mean - std, mean + std, alpha=alpha, color=line.get_color())


def _label_axes(axes, window):
    for ax, label in zip(axes, ("success rate", "crash ratio", "return")):
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{label} (rolling {window})")
        ax.grid(alpha=0.3)


def learning_curves(log: dict, n, png, title="", window=100):
    """Success rate, crash ratio and return vs episode, mean +- std over seeds.

    ``log``: episode log {field: [R, episodes]} (``rundir.episode_log``); ``n`` [R]: episodes done per seed.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    if len(n) and int(np.min(n)) > 0:
        _plot_runs(axes, log, n, f"mean of {len(n)} seeds", window, 0.25)
        axes[0].legend()
    _label_axes(axes, window)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def compare_curves(groups: dict, png, title="", window=100):
    """Several runs' learning curves on shared axes: {label: (episode log, episodes per seed)} -> success,
    crash, return (rolling `window` episodes), mean +- std over each run's seeds."""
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
