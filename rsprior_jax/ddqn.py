"""Double DQN building blocks as pure array functions.

Nothing here owns a network or an optimiser: callers evaluate Q-values with
their own online/target parameters and pass the arrays in. All functions are
jittable, and scalars such as ``gamma``, ``epsilon`` or ``period`` may be traced.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax


def _take(q: jax.Array, action: jax.Array) -> jax.Array:
    """``q[b, action[b]]`` for ``q [B, A]``, ``action [B] int`` -> ``[B]``."""
    return jnp.take_along_axis(q, action[:, None].astype(jnp.int32), axis=-1)[:, 0]


def double_q_target(
    q_next_online: jax.Array,
    q_next_target: jax.Array,
    reward: jax.Array,
    terminated: jax.Array,
    gamma: float | jax.Array,
) -> jax.Array:
    """Double DQN bootstrap target (van Hasselt et al., 2016).

    The online network picks the next action and the target network values
    it; decoupling selection from evaluation is what removes the max-operator
    overestimation of plain DQN.

    Only true termination stops bootstrapping. A time-limit truncation is not
    a terminal state of the MDP, so callers must pass ``terminated`` and not
    ``terminated | truncated``; truncated steps still bootstrap from s'.

    Args:
      q_next_online: ``[B, A]`` online-network Q(s', .).
      q_next_target: ``[B, A]`` target-network Q(s', .).
      reward: ``[B]`` float reward r.
      terminated: ``[B] bool``, s' is terminal.
      gamma: discount, scalar.

    Returns:
      ``[B]`` target ``r + gamma * (1 - terminated) * Q_target(s', argmax_a Q_online(s', a))``.
      No gradient is stopped here; :func:`td_loss` does that.
    """
    a_star = jnp.argmax(q_next_online, axis=-1)
    q_eval = _take(q_next_target, a_star)
    not_done = 1.0 - terminated.astype(q_eval.dtype)
    return reward.astype(q_eval.dtype) + gamma * not_done * q_eval


def td_loss(
    q: jax.Array,
    action: jax.Array,
    target: jax.Array,
    huber_delta: float = 1.0,
) -> tuple[jax.Array, jax.Array]:
    """Huber TD loss on the taken action.

    Args:
      q: ``[B, A]`` online Q(s, .).
      action: ``[B] int32`` actions taken in s.
      target: ``[B]`` bootstrap target; gradients are stopped through it so
        the loss only moves Q(s, a), never the target.
      huber_delta: Huber transition point between quadratic and linear.

    Returns:
      ``(loss [], td_error [B])`` with ``td_error = q[action] - target`` and
      loss the batch mean of ``optax.huber_loss(td_error, delta=huber_delta)``.
    """
    td_error = _take(q, action) - jax.lax.stop_gradient(target)
    loss = jnp.mean(optax.huber_loss(td_error, delta=huber_delta))
    return loss, td_error


def hard_target_update(
    online_params: Any,
    target_params: Any,
    update_count: int | jax.Array,
    period: int | jax.Array,
) -> Any:
    """Copy online -> target parameters every ``period`` gradient updates.

    ``update_count`` counts optimiser updates, not env steps, so the target
    refresh rate is independent of how many envs or steps per update are used.
    The copy fires whenever ``update_count % period == 0`` (including 0, where
    the two are normally equal anyway). ``jnp.where`` instead of a Python
    branch keeps it jittable with traced ``update_count`` and ``period``.

    Args:
      online_params: pytree of online parameters.
      target_params: pytree with the same structure.
      update_count: ``[] int`` gradient updates done so far.
      period: ``[] int`` copy period, ``>= 1``.

    Returns:
      New target parameters pytree.
    """
    if isinstance(period, int) and period < 1:
        raise ValueError(f"period must be >= 1, got {period}.")
    do_copy = (update_count % period) == 0
    return jax.tree.map(lambda o, t: jnp.where(do_copy, o, t), online_params, target_params)


def epsilon_greedy(key: jax.Array, q: jax.Array, epsilon: float | jax.Array) -> jax.Array:
    """Per-row epsilon-greedy actions.

    Args:
      key: PRNG key.
      q: ``[B, A]`` Q-values.
      epsilon: scalar probability of a uniformly random action (may be traced).

    Returns:
      ``[B] int32`` actions; with probability ``epsilon`` uniform over all A
      actions (which may coincide with the greedy one), else ``argmax q``.
    """
    batch, num_actions = q.shape
    k_explore, k_action = jax.random.split(key)
    greedy = jnp.argmax(q, axis=-1).astype(jnp.int32)
    random_action = jax.random.randint(k_action, (batch,), 0, num_actions, dtype=jnp.int32)
    # uniform is in [0, 1), so epsilon = 0 never explores and epsilon = 1 always does.
    explore = jax.random.uniform(k_explore, (batch,)) < epsilon
    return jnp.where(explore, random_action, greedy)


def linear_epsilon(
    step: int | jax.Array,
    start: float,
    end: float,
    decay_steps: int | jax.Array,
) -> jax.Array:
    """Linear anneal from ``start`` at step 0 to ``end`` at ``decay_steps``, flat after.

    Returns:
      ``[] float32`` epsilon.
    """
    # max(.., 1) keeps decay_steps = 0 meaning "already at end" instead of 0/0.
    frac = jnp.clip(jnp.asarray(step, jnp.float32) / jnp.maximum(decay_steps, 1), 0.0, 1.0)
    return jnp.asarray(start + frac * (end - start), jnp.float32)
