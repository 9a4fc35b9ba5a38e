"""Figures written by the driver (host-side, matplotlib with the Agg backend)."""

from __future__ import annotations

import numpy as np


def rolling(x, window):
    """Trailing mean over up to `window` values, same length as x."""
    c = np.cumsum(np.insert(np.asarray(x, float), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(0, idx - window)
    return (c[idx] - c[lo]) / (idx - lo)


def read_csv(path) -> dict:
    """A numeric CSV file -> {column: float array}."""
    import csv
    with open(path) as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {h: np.array([float(r[i]) for r in body]) for i, h in enumerate(header)}


def learning_curves(episodes_csv, png, title="", window=100):
    """Success rate, crash ratio and return vs episode: mean +- std over seeds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = read_csv(episodes_csv)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    if len(data.get("seed", ())):
        seeds = np.unique(data["seed"]).astype(int)
        n = min(int((data["seed"] == s).sum()) for s in seeds)
        for ax, field, label in zip(axes, ("reached", "crashed", "return"), ("success rate", "crash ratio", "return")):
            curves = np.stack([rolling(data[field][data["seed"] == s][:n], window) for s in seeds])
            mean, std = curves.mean(0), curves.std(0)
            x = np.arange(1, n + 1)
            ax.plot(x, mean, label=f"mean of {len(seeds)} seeds")
            ax.fill_between(x, mean - std, mean + std, alpha=0.25)
            ax.set_xlabel("episode")
            ax.set_ylabel(f"{label} (rolling {window})")
            ax.grid(alpha=0.3)
        axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def compare_curves(groups: dict, png, title="", window=100):
    """Several runs' learning curves on shared axes: {label: episodes.csv} -> success, crash, return
    (rolling `window` episodes), mean +- std over each run's seeds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for label, path in groups.items():
        data = read_csv(path)
        if not len(data.get("seed", ())):
            continue
        seeds = np.unique(data["seed"]).astype(int)
        n = min(int((data["seed"] == s).sum()) for s in seeds)
        for ax, field in zip(axes, ("reached", "crashed", "return")):
            curves = np.stack([rolling(data[field][data["seed"] == s][:n], window) for s in seeds])
            mean, std = curves.mean(0), curves.std(0)
            x = np.arange(1, n + 1)
            (line,) = ax.plot(x, mean, label=f"{label} ({len(seeds)} seeds)")
            ax.fill_between(x, mean - std, mean + std, alpha=0.15, color=line.get_color())
    for ax, label in zip(axes, ("success rate", "crash ratio", "return")):
        ax.set_xlabel("episode")
        ax.set_ylabel(f"{label} (rolling {window})")
        ax.grid(alpha=0.3)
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
