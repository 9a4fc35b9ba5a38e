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
