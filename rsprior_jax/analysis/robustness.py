"""The lights-off test (the paper's robustness test): the camera is dark for a window of steps mid-episode.

Both rollouts start from the same states (same key); they are identical until the lights
go off, so the episodes still running then ("tested") are the same in both, and the
lights-on rollout is the reference for what blindness changed.
"""

from __future__ import annotations

import numpy as np


def _fraction(event: np.ndarray, among: np.ndarray) -> np.ndarray:
    """Per run [R]: share of the episodes in `among` [R, E] where `event` [R, E] holds (NaN if none)."""
    n = among.sum(-1)
    return np.where(n > 0, (event & among).sum(-1) / np.maximum(n, 1), np.nan)


def summarize(lit: dict, dark: dict, dark_start: int, dark_steps: int) -> dict:
    """Per-run lists and mean/std over runs of the blind-window outcome.

    `lit` and `dark` are rollout records (``rollouts.make_rollout``) without and with the
    lights-off window ``[dark_start, dark_start + dark_steps)``.
    """
    t = np.arange(dark["live"].shape[-1])
    window, after = (t >= dark_start) & (t < dark_start + dark_steps), t >= dark_start + dark_steps
    live = dark["live"]
    tested = live[..., dark_start]
    back = live[..., dark_start + dark_steps]

    def ever(rec, flag, when=True):
        return np.any(rec[flag] & rec["live"] & when, -1)

    per_run = {
        "tested": tested.sum(-1),
        "crash_while_dark": _fraction(ever(dark, "crashed", window), tested),
        "reached_while_dark": _fraction(ever(dark, "reached", window), tested),
        "running_when_lights_on": back.sum(-1),
        "success_after_lights_on": _fraction(ever(dark, "reached", after), back),
        "success": _fraction(ever(dark, "reached"), tested),
        "crash": _fraction(ever(dark, "crashed"), tested),
        "lights_on_success": _fraction(ever(lit, "reached"), tested),
        "lights_on_crash": _fraction(ever(lit, "crashed"), tested),
    }
    out = {"dark_start_step": dark_start, "dark_steps": dark_steps,
           "definitions": {
               "tested": "episodes still running when the lights went off",
               "crash_while_dark": "share of tested episodes that crashed while dark",
               "reached_while_dark": "share of tested episodes that reached the target while dark",
               "running_when_lights_on": "tested episodes still running when the lights came back",
               "success_after_lights_on": "share of those that then reached the target",
               "success": "share of tested episodes that reached the target",
               "crash": "share of tested episodes that crashed",
               "lights_on_success": "the same episodes' success with the lights never off",
               "lights_on_crash": "the same episodes' crash rate with the lights never off"}}
    for name, values in per_run.items():
        out[name] = np.asarray(values).tolist()
        finite = values[np.isfinite(values)]
        out[f"{name}_mean"] = float(finite.mean()) if finite.size else float("nan")
        out[f"{name}_std"] = float(finite.std()) if finite.size else float("nan")
    return out
