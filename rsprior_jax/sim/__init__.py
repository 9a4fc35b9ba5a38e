"""Simulation: the Waffle robot, arena parsing, planar physics, ray-cast sensors, crashes."""

import jax
import numpy as np

from rsprior_jax.sim.arena import ArenaSpec, load_arena
from rsprior_jax.sim import robot

__all__ = ["ArenaSpec", "load_arena", "on_device", "robot"]


def on_device(x, dtype):
    """Host array `x` as `dtype` on the device: cast on the host and moved as it is, where ``jnp.asarray(x, dtype)``
    would compile a program for the cast or copy (one per dtype and shape, before the first chunk)."""
    return jax.device_put(np.asarray(x, dtype))
