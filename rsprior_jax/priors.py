"""Robotic priors for state-representation learning, vectorised over a batch.

Two families of priors share one implementation and differ only in which
pairs of transitions each loss compares:

* ``kind="reward"``: the reward-shaped priors of Botteghi et al. (ICPR 2020),
  where pairs are matched on reward (change) instead of on action.
* ``kind="action"``: the original priors of Jonschkowski & Brock (2015),
  where pairs are matched on equal actions.

Every pairwise loss is evaluated over all ordered pairs ``i != j`` of the
batch at once with ``[B, B]`` masks, and averaged over the qualifying pairs.

Use under jit as ``jax.jit(prior_losses, static_argnames="kind")``; the
tolerances may be traced, so they can be swept without recompiling.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

KINDS = ("reward", "action")

DEFAULT_WEIGHTS = dict(
    w_temporal=3.0,
    w_proportionality=15.0,
    w_causality=15.0,
    w_repeatability=15.0,
    w_reg=3.0,
)

_LOSS_WEIGHT_KEYS = (
    ("temporal_coherence", "w_temporal"),
    ("proportionality", "w_proportionality"),
    ("causality", "w_causality"),
    ("repeatability", "w_repeatability"),
)


def _masked_mean(values: jax.Array, mask: jax.Array) -> jax.Array:
    """Mean of ``values`` where ``mask`` holds; exactly 0 when it never holds.

    values: any shape float; mask: same shape bool. Returns a scalar.
    ``where`` rather than multiplication keeps masked-out entries from
    leaking NaN/inf into the sum, and the count floor of 1 keeps an empty
    mask at 0 with finite gradients.
    """
    total = jnp.sum(jnp.where(mask, values, 0.0))
    count = jnp.sum(mask.astype(values.dtype))
    return total / jnp.maximum(count, 1.0)


def _safe_norm(sq_norm: jax.Array) -> jax.Array:
    """sqrt of a non-negative array with a zero (not NaN) gradient at 0.

    sq_norm: any shape float, >= 0. A plain sqrt has an infinite derivative
    at 0, which ``s_next == s`` rows would otherwise hit; the double ``where``
    keeps the value exact while routing the 0 case away from sqrt's pole.
    """
    positive = sq_norm > 0.0
    safe = jnp.where(positive, sq_norm, 1.0)
    return jnp.where(positive, jnp.sqrt(safe), 0.0)


def prior_losses(
    s: jax.Array,
    s_next: jax.Array,
    reward: jax.Array,
    reward_next: jax.Array,
    action: jax.Array,
    valid: jax.Array,
    kind: str = "reward",
    reward_change_tol: float | jax.Array = 0.05,
    reward_diff_tol: float | jax.Array = 0.05,
) -> dict[str, jax.Array]:
    """The four prior losses of one batch of transitions.

    Row ``i`` is one transition.

    Args:
      s: ``[B, n] float32`` state before ``action[i]``.
      s_next: ``[B, n] float32`` state after ``action[i]``;
        ``ds_i = s_next[i] - s[i]``.
      reward: ``[B]`` reward earned by ``action[i]``.
      reward_next: ``[B]`` reward of the following transition;
        ``dr_i = reward_next[i] - reward[i]``.
      action: ``[B] int32`` action taken in transition ``i``.
      valid: ``[B] bool``; False where the following transition belongs to
        another episode, so ``ds_i`` / ``dr_i`` of that row are meaningless.
      kind: ``"reward"`` or ``"action"`` (static under jit).
      reward_change_tol: pairs with ``|dr_j - dr_i| < tol`` count as having
        the same reward change (``kind="reward"`` only).
      reward_diff_tol: pairs with ``|r_j - r_i| > tol`` count as having
        different rewards (causality).

    Returns:
      Dict of scalars ``temporal_coherence``, ``proportionality``,
      ``causality``, ``repeatability``. Each is the mean over qualifying
      rows / ordered pairs ``i != j`` and exactly 0 if none qualify.

    Pair selection:
      * ``kind="reward"``: proportionality and repeatability use pairs with
        both rows valid and ``|dr_j - dr_i| < reward_change_tol``; causality
        uses pairs with ``|r_j - r_i| > reward_diff_tol``.
      * ``kind="action"``: proportionality and repeatability use pairs with
        both rows valid and equal actions; causality uses pairs with equal
        actions and ``|r_j - r_i| > reward_diff_tol``.
      Causality reads only ``s[i]`` and ``reward[i]``, which belong to the
      row's own transition, so it ignores ``valid``: every row qualifies.

    Raises:
      ValueError: if ``kind`` is not one of ``KINDS`` (at trace time).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}.")

    s = jnp.asarray(s)
    s_next = jnp.asarray(s_next)
    dtype = s.dtype
    reward = jnp.asarray(reward, dtype)
    reward_next = jnp.asarray(reward_next, dtype)
    action = jnp.asarray(action)
    valid = jnp.asarray(valid, bool)

    batch = s.shape[0]
    ds = s_next - s  # [B, n]
    ds_sq = jnp.sum(jnp.square(ds), axis=-1)  # [B]
    ds_norm = _safe_norm(ds_sq)  # [B]
    dr = reward_next - reward  # [B]

    # Entry [i, j] of every pairwise array describes the pair (i, j).
    not_self = ~jnp.eye(batch, dtype=bool)  # [B, B]
    both_valid = valid[:, None] & valid[None, :]  # [B, B]
    reward_differs = (
        jnp.abs(reward[None, :] - reward[:, None]) > reward_diff_tol
    )  # [B, B]

    if kind == "reward":
        same_change = jnp.abs(dr[None, :] - dr[:, None]) < reward_change_tol
        dynamics_pairs = not_self & both_valid & same_change
        causality_pairs = not_self & reward_differs
    else:
        same_action = action[None, :] == action[:, None]
        dynamics_pairs = not_self & both_valid & same_action
        causality_pairs = not_self & same_action & reward_differs

    state_sq_dist = jnp.sum(
        jnp.square(s[None, :, :] - s[:, None, :]), axis=-1
    )  # [B, B]
    similarity = jnp.exp(-state_sq_dist)  # [B, B]
    change_sq_dist = jnp.sum(
        jnp.square(ds[None, :, :] - ds[:, None, :]), axis=-1
    )  # [B, B]
    norm_gap_sq = jnp.square(ds_norm[None, :] - ds_norm[:, None])  # [B, B]

    return {
        "temporal_coherence": _masked_mean(ds_sq, valid),
        "proportionality": _masked_mean(norm_gap_sq, dynamics_pairs),
        "causality": _masked_mean(similarity, causality_pairs),
        "repeatability": _masked_mean(
            similarity * change_sq_dist, dynamics_pairs
        ),
    }


def l2_regularisation(params) -> jax.Array:
    """Mean of the squares of every parameter (weights and biases) of a pytree.

    A mean rather than a sum keeps the paper's weight (3) meaningful whatever the
    network's size: a sum over ~10^5 parameters would dominate the prior terms.
    Returns a float32 scalar (0 for an empty tree).
    """
    leaves = jax.tree_util.tree_leaves(params)
    if not leaves:
        return jnp.zeros((), jnp.float32)
    total = sum(jnp.sum(jnp.square(leaf)) for leaf in leaves)
    count = sum(leaf.size for leaf in leaves)
    return (total / count).astype(jnp.float32)


def total_loss(
    losses: dict[str, jax.Array], weights: dict[str, jax.Array], params
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Weighted sum of the prior losses plus L2 regularisation of ``params``.

    Args:
      losses: output of ``prior_losses`` (scalars).
      weights: exactly the keys of ``DEFAULT_WEIGHTS``; values may be traced
        scalars so they can be swept without recompiling.
      params: pytree whose leaves are regularised by ``l2_regularisation``.

    Returns:
      ``(total, terms)``: ``total`` is a scalar; ``terms`` holds the
      unweighted four losses, ``"regularisation"`` and ``"total"``.

    Raises:
      ValueError: if ``weights`` does not have exactly the expected keys.
    """
    if set(weights) != set(DEFAULT_WEIGHTS):
        raise ValueError(
            f"weights must have exactly the keys {sorted(DEFAULT_WEIGHTS)}, "
            f"got {sorted(weights)}."
        )
    regularisation = l2_regularisation(params)
    total = weights["w_reg"] * regularisation
    for loss_key, weight_key in _LOSS_WEIGHT_KEYS:
        total = total + weights[weight_key] * losses[loss_key]
    terms = {loss_key: losses[loss_key] for loss_key, _ in _LOSS_WEIGHT_KEYS}
    terms["regularisation"] = regularisation
    terms["total"] = total
    return total, terms
