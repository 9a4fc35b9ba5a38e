"""Orthogonal Procrustes fits between two sets of states, and folding a fit into a Dense layer.

The prior losses do not change when state space is rotated, reflected or shifted, so two
State-Net updates may give states that differ by such a map. ``procrustes`` finds the best one
(no scaling) from new states onto old states of the same observations: its residual measures how
much the representation really changed, and ``fold_into_dense`` applies it to the State-Net's last
layer, so the states the Q-Net sees stay continuous across an update.

A leaf module of pure ``jnp`` functions (jittable, vmappable).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_TINY = 1e-12
# Full float32 products: a GPU's default (TF32) would round the fit and the folded layer by about 1e-3.
_HIGHEST = jax.lax.Precision.HIGHEST


def _mm(x, y):
    return jnp.matmul(x, y, precision=_HIGHEST)


def procrustes(new: jax.Array, old: jax.Array):
    """The rotation/reflection + translation that best maps ``new`` onto ``old``.

    Args:
      new, old: ``[P, n]`` float states of the same P observations.

    Returns:
      ``(R, t, residual, scale_ratio)``: ``R`` ``[n, n]`` orthogonal and ``t`` ``[n]`` minimise
      ``||new @ R + t - old||_F``; ``residual`` = that minimum / ``||old - mean(old)||_F`` (0: the
      same states up to rotation/reflection and shift; about sqrt(2) or more: unrelated ones);
      ``scale_ratio`` = ``||new - mean(new)||_F / ||old - mean(old)||_F`` (the spread of the new
      states relative to the old, which ``R`` cannot change). Scalars are float32.
    """
    new = jnp.asarray(new, jnp.float32)
    old = jnp.asarray(old, jnp.float32)
    mu_new, mu_old = new.mean(0), old.mean(0)
    a, b = new - mu_new, old - mu_old
    # max_k tr(R^T a^T b) over orthogonal R: R = U V^T from the SVD a^T b = U S V^T.
    u, _, vt = jnp.linalg.svd(_mm(a.T, b), full_matrices=False)
    rot = _mm(u, vt)
    t = mu_old - _mm(mu_new, rot)
    old_norm = jnp.sqrt(jnp.sum(jnp.square(b)))
    residual = jnp.sqrt(jnp.sum(jnp.square(_mm(new, rot) + t - old))) / jnp.maximum(old_norm, _TINY)
    scale_ratio = jnp.sqrt(jnp.sum(jnp.square(a))) / jnp.maximum(old_norm, _TINY)
    return rot, t, residual, scale_ratio


def fold_into_dense(kernel: jax.Array, bias: jax.Array, rot: jax.Array, t: jax.Array):
    """A Dense layer's (kernel [m, n], bias [n]) after the map ``y -> y @ rot + t`` of its output.

    ``x @ K' + b'`` = ``(x @ K + b) @ rot + t`` for every x: ``K' = K @ rot``, ``b' = b @ rot + t``.
    """
    return _mm(kernel, rot), _mm(bias, rot) + t


def apply(states: jax.Array, rot: jax.Array, t: jax.Array) -> jax.Array:
    """``states @ rot + t``: states [P, n] mapped by a fit of ``procrustes``."""
    return _mm(states, rot) + t


def fold_into_input(kernel: jax.Array, bias: jax.Array, rot: jax.Array, t: jax.Array):
    """A Dense layer's (kernel [n, m], bias [m]) that reads ``y' = y @ rot + t`` and gives what it gave for y.

    ``y = (y' - t) @ rot^T`` (rot orthogonal), so ``K' = rot^T @ K``, ``b' = b - t @ rot^T @ K``.
    """
    k = _mm(rot.T, kernel)
    return k, bias - _mm(t, k)
