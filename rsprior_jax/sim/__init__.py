"""Simulation: the Waffle robot, arena parsing, planar physics, ray-cast sensors, crashes."""

from rsprior_jax.sim.arena import ArenaSpec, load_arena
from rsprior_jax.sim import robot

__all__ = ["ArenaSpec", "load_arena", "robot"]
