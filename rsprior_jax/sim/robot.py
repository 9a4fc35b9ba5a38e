"""TurtleBot3 Waffle constants and differential-drive kinematics.

Discrete actions map to a commanded (v, w); the command is turned into left/right wheel
speeds, clipped to the motors' limit, and turned back into the (v, w) the base can follow.
"""

import jax.numpy as jnp
import numpy as np

WHEEL_RADIUS = 0.033  # m
WHEEL_SEPARATION = 0.287  # m
MAX_LINEAR_SPEED = 0.26  # m/s
MAX_ANGULAR_SPEED = 1.82  # rad/s
MAX_WHEEL_SPEED = MAX_LINEAR_SPEED / WHEEL_RADIUS  # rad/s, ~7.88
FOOTPRINT_LENGTH = 0.281  # m, along x
FOOTPRINT_WIDTH = 0.306  # m, along y

ACTION_NAMES = ("forward", "turn_right", "turn_left")
NUM_ACTIONS = len(ACTION_NAMES)

# (v [m/s], w [rad/s]) per action. Turns keep a little forward speed, as the original
# TurtleBot3 navigation agents did, so the robot never spins on the spot forever.
DEFAULT_ACTION_TABLE = ((0.26, 0.0), (0.06, -1.2), (0.06, 1.2))


def wheel_speeds(v, w):
    """Commanded body velocity -> (left, right) wheel angular speeds [rad/s], clipped."""
    left = (v - 0.5 * w * WHEEL_SEPARATION) / WHEEL_RADIUS
    right = (v + 0.5 * w * WHEEL_SEPARATION) / WHEEL_RADIUS
    return (jnp.clip(left, -MAX_WHEEL_SPEED, MAX_WHEEL_SPEED),
            jnp.clip(right, -MAX_WHEEL_SPEED, MAX_WHEEL_SPEED))


def body_velocity(left, right):
    """(left, right) wheel speeds [rad/s] -> body (v [m/s], w [rad/s])."""
    v = 0.5 * WHEEL_RADIUS * (left + right)
    w = WHEEL_RADIUS * (right - left) / WHEEL_SEPARATION
    return v, w


def action_command(action, action_table):
    """Discrete action [] int32 -> the (v, w) the base can follow, after wheel limits.

    `action_table` is a static tuple of (v, w) pairs, one per action.
    """
    table = jnp.asarray(np.asarray(action_table, np.float32))
    v, w = table[action, 0], table[action, 1]
    return body_velocity(*wheel_speeds(v, w))
