"""Figures of the analysis (matplotlib, Agg backend): PCA variance, t-SNE, lights-off trajectories."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402


def pca_variance(png: str, ratios: np.ndarray, k: int, threshold: float, title: str = ""):
    """Explained-variance ratio per principal component and its cumulative sum, k marked."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    idx = np.arange(1, len(ratios) + 1)
    ax.bar(idx, ratios, color=["tab:blue" if i <= k else "tab:gray" for i in idx], label="per component")
    ax.plot(idx, np.cumsum(ratios), "o-", color="tab:orange", label="cumulative")
    ax.axhline(threshold, ls="--", color="k", lw=0.8, label=f"threshold {threshold:g}")
    ax.set_xlabel("principal component")
    ax.set_ylabel("explained variance ratio")
    ax.set_title(f"{title}\n{k} component(s) reach {threshold:g} of the variance")
    ax.set_xticks(idx if len(idx) <= 20 else idx[::max(1, len(idx) // 10)])
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def _save_embedding(fig, ax, png, title):
    """Axes without ticks (embedding coordinates mean nothing), title, save, close."""
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def tsne(png: str, embedding: np.ndarray, colour: np.ndarray, label: str, title: str = "", cmap: str = "viridis"):
    """A 2-D t-SNE embedding [N, 2] of the learned states, coloured by a ground-truth value [N]."""
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    sc = ax.scatter(embedding[:, 0], embedding[:, 1], c=colour, s=6, cmap=cmap)
    fig.colorbar(sc, ax=ax, label=label)
    _save_embedding(fig, ax, png, title)


def tsne_groups(png: str, embedding: np.ndarray, group: np.ndarray, names: list[str], title: str = ""):
    """A 2-D t-SNE embedding [N, 2] coloured by a category [N] int (index into `names`)."""
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    for g, name in enumerate(names):
        ax.scatter(*embedding[group == g].T, s=6, color=f"C{g % 10}", label=name)
    ax.legend(fontsize=8, markerscale=2)
    _save_embedding(fig, ax, png, title)


def _arena(ax, spec, reach_distance):
    for (cx, cy), (hx, hy), yaw in zip(spec.obstacle_center, spec.obstacle_half, spec.obstacle_yaw):
        ax.add_patch(Rectangle((cx - hx, cy - hy), 2 * hx, 2 * hy, angle=np.degrees(yaw), rotation_point="center",
                               color="0.55"))
    (sx, sy), (shx, shy) = spec.start_center, spec.start_half
    ax.add_patch(Rectangle((sx - shx, sy - shy), 2 * shx, 2 * shy, fill=False, ls=":", color="tab:blue"))
    for tx, ty in spec.targets:
        ax.add_patch(Circle((tx, ty), reach_distance, color="tab:green", alpha=0.35))


def _path(rec, run, episode, steps):
    """x-y [len(steps) + 1, 2] of an episode over the given step indices (poses before, then after each step)."""
    return np.concatenate([rec["pose"][run, episode, steps[:1], :2], rec["next_pose"][run, episode, steps, :2]])


def lights_off_trajectories(png: str, spec, reach_distance: float, lit: dict, dark: dict, run: int,
                            episodes: np.ndarray, title: str = ""):
    """x-y paths of `episodes` of one run with the lights-off window (black), lights-on reference dashed."""
    fig, ax = plt.subplots(figsize=(6, 6))
    _arena(ax, spec, reach_distance)
    for i, e in enumerate(episodes):
        colour = f"C{i % 10}"
        steps = np.flatnonzero(lit["live"][run, e])
        ax.plot(*_path(lit, run, e, steps).T, ls="--", lw=0.9, color=colour, alpha=0.6)
        steps = np.flatnonzero(dark["live"][run, e])
        ax.plot(*_path(dark, run, e, steps).T, lw=1.4, color=colour)
        blind = steps[dark["dark"][run, e, steps]]
        if blind.size:
            ax.plot(*_path(dark, run, e, blind).T, lw=3.0, color="k", solid_capstyle="round")
        end = dark["next_pose"][run, e, steps[-1], :2]
        if dark["crashed"][run, e, steps[-1]]:
            ax.plot(*end, "x", color="tab:red", ms=10, mew=2.5)
        elif dark["reached"][run, e, steps[-1]]:
            ax.plot(*end, "*", color="tab:green", ms=13)
        ax.plot(*dark["pose"][run, e, 0, :2], "o", color=colour, ms=5)
    ax.plot([], [], "k", lw=3, label="lights off")
    ax.plot([], [], "0.3", ls="--", lw=0.9, label="same start, lights on")
    ax.plot([], [], "x", color="tab:red", mew=2.5, ls="", label="crash")
    ax.plot([], [], "*", color="tab:green", ls="", label="target reached")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
