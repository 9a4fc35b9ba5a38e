"""The recorded greedy rollouts (``acting.rollout(..., record=True)``, stacked over runs) as samples.

Records are ``{name: [R, E, T, ...]}`` host arrays: R runs, E episodes, T steps (see
``rsprior_jax.acting.rollout``); a step counts while ``live`` (its slot's first episode runs).
"""

from __future__ import annotations

import numpy as np

GROUND_TRUTH = ("x", "y", "cos_theta", "sin_theta", "distance", "heading_error")
"""Ground-truth columns of ``samples``; target_x and/or target_y follow where the rollouts' targets differ in them."""
POSE_COLUMNS = 4
"""The first columns (x, y, cos, sin of the heading): the ground truth of KNN-MSE."""


def samples(records: dict, run: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """The live steps of one run -> (states [N, n], ground truth [N, G], ground-truth names)."""
    live = records["live"][run]
    pose = records["pose"][run][live].astype(np.float64)
    columns = [pose[:, 0], pose[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2]),
               records["distance"][run][live], records["heading_error"][run][live]]
    names = GROUND_TRUTH
    target = records["target"][run][live]
    for axis, name in enumerate(("target_x", "target_y")):
        if np.ptp(target[:, axis]) > 0:  # a constant column would count as "uncorrelated"
            columns.append(target[:, axis])
            names += (name,)
    return records["state"][run][live].astype(np.float64), np.stack(columns, -1).astype(np.float64), names


def fit_split(records: dict, run: int) -> int:
    """Rows of ``samples(records, run)`` from the first half of the episodes (the ridge read-out's fit part).

    Splitting by episode keeps the correlated steps of one episode on one side."""
    live = records["live"][run]
    return int(live[: live.shape[0] // 2].sum())


def probe_samples(probe: dict, run: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], int]:
    """The arena's fixed probe set through one run's State-Net -> (states [P, n], ground truth [P, G], names, split).

    probe: ``state`` [R, P, n] (each run's states of the same P observations), ``truth`` [P, 6]
    (x, y, cos and sin of the heading, distance and heading error to the target: the order of
    ``GROUND_TRUTH``), ``target`` [P, 2]. target_x / target_y follow where the targets differ, as in
    ``samples``. split: P // 2 (the probe set is in a shuffled order).
    """
    truth = np.asarray(probe["truth"], np.float64)
    if truth.shape[1] != len(GROUND_TRUTH):
        raise ValueError(f"probe truth must have the {len(GROUND_TRUTH)} columns {GROUND_TRUTH}; got {truth.shape}.")
    columns, names = [truth], GROUND_TRUTH
    target = np.asarray(probe["target"], np.float64)
    for axis, name in enumerate(("target_x", "target_y")):
        if np.ptp(target[:, axis]) > 0:
            columns.append(target[:, axis:axis + 1])
            names += (name,)
    states = np.asarray(probe["state"][run], np.float64)
    return states, np.concatenate(columns, 1), names, len(states) // 2


def outcomes(records: dict) -> dict:
    """Per run [R]: success rate, crash rate and mean return of the recorded episodes."""
    live = records["live"]
    return {"success": np.any(records["reached"] & live, -1).mean(-1),
            "crash": np.any(records["crashed"] & live, -1).mean(-1),
            "return": np.sum(records["reward"] * live, -1).mean(-1)}
