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


def outcomes(records: dict) -> dict:
    """Per run [R]: success rate, crash rate and mean return of the recorded episodes."""
    live = records["live"]
    return {"success": np.any(records["reached"] & live, -1).mean(-1),
            "crash": np.any(records["crashed"] & live, -1).mean(-1),
            "return": np.sum(records["reward"] * live, -1).mean(-1)}
