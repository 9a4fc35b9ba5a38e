"""A sweep's points from the command line: a grid of hyperparameter values (``--grid``, every combination)
or named points (``--point NAME k=v ...``), each checked before anything runs."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np

from rsprior_jax import config as C
from rsprior_jax import options as O


def parse_grid(text: str | list[str]) -> dict[str, list[float]]:
    """'name=v1,v2 name2=v3' -> {name: [v1, v2], name2: [v3]}; names from ``config.DEFAULT_HYPERS``."""
    items = " ".join(text).split() if isinstance(text, (list, tuple)) else str(text).split()
    if not items:
        raise ValueError("the grid is empty; give it as 'w_causality=5,15 w_repeatability=5,15'.")
    grid = {}
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not name:
            raise ValueError(f"grid axis {item!r} must look like name=v1,v2,...")
        if name not in C.DEFAULT_HYPERS:
            raise ValueError(f"unknown grid name {name!r}; allowed: {', '.join(C.DEFAULT_HYPERS)}.")
        if name in grid:
            raise ValueError(f"grid name {name!r} is given twice.")
        parts = [v for v in values.split(",") if v.strip()]
        if not parts:
            raise ValueError(f"grid axis {name!r} has no values; give them as {name}=v1,v2.")
        vals = []
        for v in parts:
            x = O.parse_value("grid value", name, v, 0.0)
            if not math.isfinite(x) or x < 0:
                raise ValueError(f"grid value {name}={v} is invalid; values must be finite numbers >= 0.")
            same = [u for u in vals if np.float32(u) == np.float32(x)]  # compared as the float32 the runs get
            if same:
                raise ValueError(f"grid axis {name!r} repeats the value {same[0]:g} ({values}); two points would "
                                 "train the same runs: give each value once.")
            vals.append(x)
        C.hypers(**{name: max(vals)})  # range checks (eps, gamma in [0, 1])
        grid[name] = vals
    return grid


def grid_points(grid: dict[str, list[float]]) -> list[dict[str, float]]:
    """The Cartesian product, first axis slowest."""
    names = list(grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]


POINT_NAME = re.compile(r"[A-Za-z0-9_.+-]+")


def point_label(point: dict) -> str:
    """A grid point's name: its axes as 'name=value name2=value2'."""
    return " ".join(f"{k}={v:g}" for k, v in point.items())


def parse_points(items, base: dict | None = None) -> list[tuple[str, dict[str, float]]]:
    """Repeated ``--point NAME [k=v ...]`` -> [(name, {hyperparameter: value})], in the order given.

    ``items``: one list of words per point (or one string per point). With ``base`` (the base
    hyperparameters) two points that give the same hyperparameters are refused too. Raises
    ValueError, one sentence, on anything else wrong.
    """
    points, seen = [], {}
    for words in items:
        words = str(words).split() if isinstance(words, str) else [w for x in words for w in str(x).split()]
        if not words:
            raise ValueError("a --point needs a name, e.g. --point base or --point low_tol reward_change_tol=0.002.")
        name, pairs = words[0], words[1:]
        if "=" in name:
            raise ValueError(f"point {name!r} has no name; give it as --point NAME {name} ...")
        if not POINT_NAME.fullmatch(name):
            raise ValueError(f"point name {name!r} is invalid; use letters, digits and _ - . + only.")
        if name in seen:
            raise ValueError(f"point name {name!r} is given twice.")
        over = {}
        for item in pairs:
            key, sep, value = item.partition("=")
            if not sep or not key or not value:
                raise ValueError(f"setting {item!r} of point {name!r} must look like name=value.")
            if key not in C.DEFAULT_HYPERS:
                raise ValueError(f"unknown hyperparameter {key!r} in point {name!r}; points set dynamic "
                                 f"hyperparameters only: {', '.join(C.DEFAULT_HYPERS)}.")
            if key in over:
                raise ValueError(f"hyperparameter {key!r} is given twice in point {name!r}.")
            x = O.parse_value("point value", f"{name}: {key}", value, 0.0)
            if not math.isfinite(x) or x < 0:
                raise ValueError(f"point value {name}: {key}={value} is invalid; values must be finite numbers >= 0.")
            over[key] = x
        try:
            C.hypers(**over)  # range checks (eps, gamma in [0, 1], ...)
        except ValueError as e:
            raise ValueError(f"point {name!r}: {e}") from None
        seen[name] = over
        points.append((name, over))
    if not points:
        raise ValueError("no points given; use --point NAME [k=v ...] (repeated) or --grid.")
    if base is not None:
        full = {}
        for name, over in points:
            # compared as the float32 the runs get
            key = tuple(sorted((k, float(np.float32(v))) for k, v in {**base, **over}.items()))
            if key in full:
                raise ValueError(f"points {full[key]!r} and {name!r} give the same hyperparameters; "
                                 "drop one or make them differ.")
            full[key] = name
    return points
