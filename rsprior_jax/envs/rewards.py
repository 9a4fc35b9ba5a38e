"""Distance and orientation rewards (shaped, with terminal bonuses)."""

import jax.numpy as jnp

REWARD_KINDS = ("distance", "orientation")


def shaped_reward(kind, distance, heading_error, reached, crashed, r_reached, r_crashed, eta_distance, eta_orientation):
    """r = r_reached if reached, r_crashed if crashed, else 1 - exp(eta * x).

    x is the robot-target distance [m] for ``kind="distance"`` and the absolute heading
    error [rad] for ``kind="orientation"``; eta > 0, so the shaped part is <= 0 and grows
    towards 0 as the robot nears (or faces) the target.
    """
    if kind == "distance":
        shaped = 1.0 - jnp.exp(eta_distance * distance)
    elif kind == "orientation":
        shaped = 1.0 - jnp.exp(eta_orientation * jnp.abs(heading_error))
    else:
        raise ValueError(f"reward kind {kind!r} is unknown; use one of {REWARD_KINDS}.")
    return jnp.where(reached, r_reached, jnp.where(crashed, r_crashed, shaped)).astype(jnp.float32)
