"""Replays filled with random transitions, for tests of what reads a replay (a State-Net's passes, its losses)."""

import jax
import jax.numpy as jnp
import numpy as np


def random_replay(replay, seed=0):
    """`replay` (one run's) with every slot written: images uniform bytes, flags 5% true, small integers, floats in
    [0.1, 3.5] (LiDAR ranges, rewards)."""
    rng = np.random.default_rng(seed)
    leaves, tree = jax.tree_util.tree_flatten(replay.data)

    def fill(x):
        if x.dtype == jnp.uint8:
            return jnp.asarray(rng.integers(0, 256, x.shape), jnp.uint8)
        if x.dtype == jnp.bool_:
            return jnp.asarray(rng.random(x.shape) < 0.05)
        if jnp.issubdtype(x.dtype, jnp.integer):
            return jnp.asarray(rng.integers(0, 3, x.shape), x.dtype)
        return jnp.asarray(rng.uniform(0.1, 3.5, x.shape), x.dtype)

    capacity = leaves[0].shape[1]
    return replay.replace(data=jax.tree_util.tree_unflatten(tree, [fill(x) for x in leaves]),
                          count=jnp.int32(capacity))
