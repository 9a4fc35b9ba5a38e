"""When State-Net updates happen: the schedule of a run's updates, and the "coalesce" release rule.

A run updates its State-Net when it has completed its next K episodes (``state_update_every``, the
first after ``random_episodes``), at most ``max_state_updates`` times (0: unbounded) and never at the
end of its budget. In ``state_update_mode="coalesce"`` a due run waits until ``coalesce_release``
lets all waiting runs update at once (train.py's module docstring tells the whole mode). All
functions here are pure; the per-run ones take arrays [R] of the run counters.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from rsprior_jax.config import STATE_UPDATED, TrainConfig


def state_update_count(config: TrainConfig) -> int:
    """The most State-Net updates a run can have in its budget (the schedule, without ``max_state_updates``)."""
    if config.representation not in STATE_UPDATED or config.episodes <= config.random_episodes:
        return 0
    return math.ceil((config.episodes - config.random_episodes) / config.state_update_every)


def chunk_limit(config: TrainConfig, max_steps: int) -> int:
    """Chunks that always suffice for the episode budget: episodes end by the step limit at the latest.

    In "coalesce" mode a run also waits up to ``coalesce_wait_steps`` lockstep steps (not env steps) for
    each of its State-Net updates, so those steps are added for every update of the schedule.
    """
    steps = config.episodes / config.num_envs * max_steps
    if config.state_update_mode == "coalesce":
        steps += state_update_count(config) * config.coalesce_wait_steps
    return math.ceil(steps / config.chunk_steps) + 1


def may_update(next_state_update, state_updates, cap, episodes_budget: int):
    """[R] bool: the run's next scheduled update is within its budget and within ``max_state_updates`` (`cap`,
    0: unbounded)."""
    return (next_state_update < episodes_budget) & ((cap == 0) | (state_updates.astype(jnp.float32) < cap))


def steps_to_due(episodes, next_state_update, env_steps):
    """[R] float32: env steps until each run completes its next K episodes, at the run's own episode rate so
    far (inf before its first episode)."""
    gap = (next_state_update - episodes).astype(jnp.float32)
    rate = episodes.astype(jnp.float32) / jnp.maximum(env_steps, 1).astype(jnp.float32)
    return jnp.where(episodes > 0, gap / jnp.maximum(rate, 1e-30), jnp.inf)


def coalesce_release(due, held, update_wait, later, eta, wait_steps: int):
    """The "coalesce" release rule over the runs [R] after a lockstep step -> (release [] bool, update_wait [R]).

    due: the run has a pending State-Net update; held: it waited through this step (pending before it);
    update_wait: the steps each had waited before this step (-1: none pending); later: it will fall due
    later in its budget (not finished, the next update within the budget and ``max_state_updates``);
    eta: steps until it does (``steps_to_due``). A due run's wait counts the steps it has waited (0 on the
    step it fell due). The waiting runs are released, all at once, when the oldest has waited
    ``wait_steps`` or when no run that will fall due later is expected to do so before that deadline
    (eta <= wait_steps - oldest wait): so runs that fall due a few steps apart update together, a run far
    behind (or finished) never holds the others, and no run waits more than ``wait_steps`` steps.
    """
    wait = jnp.where(due, jnp.where(held, update_wait + 1, 0), -1)
    oldest = jnp.max(wait)  # -1: no run due
    soon = later & (eta <= (wait_steps - oldest).astype(jnp.float32))
    release = (oldest >= 0) & ((oldest >= wait_steps) | ~jnp.any(soon))
    return release, jnp.where(release & due, -1, wait).astype(jnp.int32)
