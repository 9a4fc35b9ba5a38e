"""Registered arenas and ``make``.

>>> from rsprior_jax import envs
>>> envs.names()
('env1', 'env1_two_targets', 'env2', 'env3', 'env4', 'env5')
>>> env = envs.make("env3", n_beams=40)
"""

from __future__ import annotations

import dataclasses
import os

from rsprior_jax.envs.nav import EnvConfig, EnvState, NavEnv
from rsprior_jax.sim.arena import load_arena

ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "assets", "mjcf")

_REGISTRY = {
    "env1": "env1.xml",
    "env1_two_targets": "env1_two_targets.xml",
    "env2": "env2.xml",
    "env3": "env3.xml",
    "env4": "env4.xml",
    "env5": "env5.xml",
}


def names() -> tuple:
    """Registered arena names."""
    return tuple(_REGISTRY)


def arena_path(name_or_path: str) -> str:
    """A registered name -> its bundled MJCF; an existing ``.xml`` path -> itself."""
    if name_or_path in _REGISTRY:
        return os.path.join(ASSETS, _REGISTRY[name_or_path])
    if str(name_or_path).endswith(".xml"):
        return str(name_or_path)
    raise ValueError(
        f"unknown env {name_or_path!r}; use one of {', '.join(names())} or the path of an arena MJCF (.xml)."
    )


def env_config(**overrides) -> EnvConfig:
    """An ``EnvConfig`` with `overrides`; unknown or invalid options raise ValueError."""
    fields = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown env option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}.")
    if "action_table" in overrides:
        overrides["action_table"] = tuple(tuple(float(x) for x in a) for a in overrides["action_table"])
    config = EnvConfig(**overrides)
    config.validate()
    return config


def make(name_or_path: str, **overrides) -> NavEnv:
    """Build the environment of a registered arena name or an arena MJCF path."""
    config = env_config(**overrides)
    path = arena_path(name_or_path)
    name = name_or_path if name_or_path in _REGISTRY else os.path.splitext(os.path.basename(path))[0]
    return NavEnv(name, load_arena(path), config)


__all__ = ["EnvConfig", "EnvState", "NavEnv", "names", "make", "arena_path", "env_config"]
