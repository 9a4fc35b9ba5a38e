"""Device replay ring buffer over (num_envs x capacity) time slots.

All envs step in lockstep, so one write head serves every env: slot ``t`` of
env ``e`` holds the transition that env produced at the same global step as
slot ``t`` of every other env. Storage is a pytree whose leaves are
``[num_envs, capacity, *leaf_shape]`` with the dtype of the example leaf, so a
``[H, W, 3] uint8`` camera costs one byte per channel on device.

Everything here is a pure function of a :class:`ReplayState` and is jittable;
``num_envs``, ``capacity`` and ``batch_size`` are static (they fix shapes).

The buffer knows nothing about episodes. :func:`sample_consecutive` returns
pairs that are adjacent in *time* for the same env, which may straddle an
episode reset; callers that need within-episode pairs must store a done flag
in the transition and mask on it.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct


@struct.dataclass
class ReplayState:
    """Ring buffer contents and write cursor.

    Attributes:
      data: pytree, each leaf ``[num_envs, capacity, *leaf_shape]``.
      head: ``[] int32``, next time slot to write (shared by all envs).
      count: ``[] int32``, number of written time slots, ``<= capacity``.
    """

    data: Any
    head: jax.Array
    count: jax.Array


def _dims(state: ReplayState) -> tuple[int, int]:
    """Static ``(num_envs, capacity)`` read off the first storage leaf."""
    leaf = jax.tree.leaves(state.data)[0]
    return leaf.shape[0], leaf.shape[1]


def init(example: Any, num_envs: int, capacity: int) -> ReplayState:
    """Zero-filled buffer shaped after one transition of one env.

    Args:
      example: pytree of arrays or ``jax.ShapeDtypeStruct`` describing a single
        transition of a single env (no batch dim), e.g. ``{"obs": [H, W, 3]
        uint8, "action": [] int32}``.
      num_envs: number of lockstepped envs, ``>= 1``.
      capacity: time slots per env, ``>= 2`` (consecutive pairs need two).

    Returns:
      ReplayState with leaves ``[num_envs, capacity, *leaf_shape]``, head = count = 0.
    """
    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}.")
    if int(capacity) < 2:
        raise ValueError(f"capacity must be >= 2, got {capacity}.")
    if not jax.tree.leaves(example):
        raise ValueError("example must contain at least one array leaf, got an empty pytree.")

    def zeros(x):
        # Python scalars have no .shape/.dtype; ShapeDtypeStruct and arrays do.
        if not hasattr(x, "shape") or not hasattr(x, "dtype"):
            x = jnp.asarray(x)
        return jnp.zeros((int(num_envs), int(capacity), *x.shape), x.dtype)

    return ReplayState(
        data=jax.tree.map(zeros, example),
        head=jnp.zeros((), jnp.int32),
        count=jnp.zeros((), jnp.int32),
    )


def insert(state: ReplayState, batch: Any) -> ReplayState:
    """Write one time step of every env at slot ``head`` and advance the head.

    Args:
      state: current buffer.
      batch: pytree matching ``example`` with a leading ``[num_envs]`` axis.
        Leaves are cast to the stored dtype when the cast stays within the
        same kind (e.g. int32 -> uint8); cross-kind casts such as
        float32 -> uint8 raise ``TypeError`` because they silently destroy data.

    Returns:
      Buffer with head = (head + 1) % capacity and count = min(count + 1, capacity).
    """
    num_envs, capacity = _dims(state)

    def write(store, x):
        x = jnp.asarray(x)
        if x.shape != (num_envs, *store.shape[2:]):
            raise ValueError(
                f"insert expected leaf shape {(num_envs, *store.shape[2:])}, got {x.shape}."
            )
        if x.dtype != store.dtype and not np.can_cast(x.dtype, store.dtype, casting="same_kind"):
            raise TypeError(f"insert cannot store {x.dtype} into a {store.dtype} leaf.")
        x = x.astype(store.dtype)[:, None]
        return jax.lax.dynamic_update_slice_in_dim(store, x, state.head, axis=1)

    return ReplayState(
        data=jax.tree.map(write, state.data, batch),
        head=(state.head + 1) % capacity,
        count=jnp.minimum(state.count + 1, capacity).astype(jnp.int32),
    )


def _slot(state: ReplayState, k: jax.Array, capacity: int) -> jax.Array:
    """Physical slot of the ``k``-th oldest written step (k = 0 is the oldest).

    Before the ring wraps the oldest step is slot 0 and head == count; after it
    wraps the oldest is ``head`` itself. ``head - count`` covers both cases.
    """
    return (state.head - state.count + k) % capacity


def _gather(data: Any, env: jax.Array, slot: jax.Array) -> Any:
    """``[B, *leaf_shape]`` items at ``(env[b], slot[b])`` of every leaf."""
    return jax.tree.map(lambda leaf: leaf[env, slot], data)


def sample(state: ReplayState, key: jax.Array, batch_size: int) -> Any:
    """Uniform sample (with replacement) over written ``(env, slot)`` pairs.

    Args:
      state: buffer with ``count >= 1``. With ``count == 0`` the result is
        undefined (in practice: zero-filled slot contents) but does not crash.
      key: PRNG key.
      batch_size: static number of items.

    Returns:
      pytree with leaves ``[batch_size, *leaf_shape]``.
    """
    num_envs, capacity = _dims(state)
    k_env, k_time = jax.random.split(key)
    env = jax.random.randint(k_env, (batch_size,), 0, num_envs)
    # Clamp so an empty buffer draws k = 0 rather than an empty range.
    k = jax.random.randint(k_time, (batch_size,), 0, jnp.maximum(state.count, 1))
    return _gather(state.data, env, _slot(state, k, capacity))


def sample_consecutive(state: ReplayState, key: jax.Array, batch_size: int) -> tuple[Any, Any]:
    """Uniform sample of time-adjacent pairs ``(slot t, slot t + 1)`` of one env.

    ``t`` is drawn among the ``count - 1`` written steps that have a written
    successor, so ``t`` is never the newest step and ``t + 1`` never wraps onto
    the oldest (about to be overwritten) slot. Pairs may straddle an episode
    boundary; filter with a stored done flag if that matters.

    Args:
      state: buffer with ``count >= 2``; smaller counts give undefined (but
        non-crashing) results.
      key: PRNG key.
      batch_size: static number of pairs.

    Returns:
      ``(first, second)``, pytrees with leaves ``[batch_size, *leaf_shape]``.
    """
    num_envs, capacity = _dims(state)
    k_env, k_time = jax.random.split(key)
    env = jax.random.randint(k_env, (batch_size,), 0, num_envs)
    k = jax.random.randint(k_time, (batch_size,), 0, jnp.maximum(state.count - 1, 1))
    t = _slot(state, k, capacity)
    return _gather(state.data, env, t), _gather(state.data, env, (t + 1) % capacity)


def num_transitions(state: ReplayState) -> jax.Array:
    """``[] int32`` number of stored transitions across all envs."""
    num_envs, _ = _dims(state)
    return state.count * num_envs


def continued(state: ReplayState, ended: jax.Array) -> jax.Array:
    """``[num_envs, capacity] bool``: slot t's transition is continued by slot t+1 (mod capacity), whose
    observation is then slot t's next observation: the transition did not end its episode (`ended`, e.g.
    terminated | truncated, ``[num_envs, capacity]``) and slot t+1 was written after slot t (every slot but the
    newest, ``head - 1``). Before the ring is full, the unwritten slots (all zeros, never sampled) continue each
    other, and the last slot, whose successor is the oldest written one, does not."""
    _, capacity = _dims(state)
    t = jnp.arange(capacity)
    newest = (state.head - 1) % capacity
    return ~ended & ((t != newest) & ((t != capacity - 1) | (state.count == capacity)))[None, :]
