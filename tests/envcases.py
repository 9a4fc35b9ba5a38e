"""Shared helpers of the env tests: geometry constants, envs with their jitted functions.

Compiled functions are cached per environment (`E`) so each arena / configuration is
compiled once for the whole test session.

Geometry used throughout (env1): square room, inner wall faces at x = +-1.5, y = +-1.5.
Robot frame origin = axle centre; footprint rectangle x in [-0.2045, 0.0765], y in
[-0.153, 0.153]; LiDAR at (-0.064, 0) and camera at (0.076, 0, 0.111) in the robot frame.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import envs

HALF_ROOM = 1.5
LIDAR_OFF = np.array([-0.064, 0.0])
FOOT_FRONT, FOOT_BACK, FOOT_SIDE = 0.0765, -0.2045, 0.153
FOOT_CORNERS = np.array([[FOOT_FRONT, FOOT_SIDE], [FOOT_FRONT, -FOOT_SIDE],
                         [FOOT_BACK, FOOT_SIDE], [FOOT_BACK, -FOOT_SIDE]])
DT = 0.2  # control period: 4 substeps of 0.05 s
V_MAX = 0.26
WAFFLE_XML = os.path.join(envs.ASSETS, "waffle.xml")
KEY = jax.random.PRNGKey(0)


# --------------------------------------------------------------------------- helpers


class _E:
    """An env with its jitted functions (compiled lazily, once per argument signature)."""

    def __init__(self, name, **kw):
        self.env = envs.make(name, **kw)
        env = self.env
        self.reset = jax.jit(env.reset)
        self.step = jax.jit(env.step)
        self.observe = jax.jit(env.observe)
        self.phys = jax.jit(env.physics.step)
        self.breset = jax.jit(jax.vmap(env.reset))
        self.traces = 0

        def counted_step(state, action):
            self.traces += 1  # runs only while tracing
            return jax.vmap(env.step)(state, action)

        self.bstep = jax.jit(counted_step)

    def lidar(self, pose, key=KEY):
        return np.asarray(self.observe(jnp.asarray(pose, jnp.float32), jnp.bool_(False), key)["lidar"])

    def camera(self, pose, lights_off=False):
        return np.asarray(self.observe(jnp.asarray(pose, jnp.float32), jnp.bool_(lights_off), KEY)["camera"])

    def state_at(self, pose, key=KEY):
        s = self.reset(key)
        return s.replace(qpos=jnp.asarray(pose, jnp.float32), qvel=jnp.zeros(3, jnp.float32))

    def act(self, state, action):
        return self.step(state, jnp.int32(action))


_CACHE = {}


def E(name="env1", **kw) -> _E:
    k = (name, tuple(sorted(kw.items())))
    if k not in _CACHE:
        _CACHE[k] = _E(name, **kw)
    return _CACHE[k]


def rot(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def pose_with_lidar_at(lx, ly, yaw):
    """Robot pose whose LiDAR (offset rotates with the robot) sits at (lx, ly)."""
    xy = np.array([lx, ly]) - rot(yaw) @ LIDAR_OFF
    return np.array([xy[0], xy[1], yaw])


def square_range(p, phi, half=HALF_ROOM):
    """Distance from p (inside the square room) along world angle phi to the first wall."""
    c, s = math.cos(phi), math.sin(phi)
    ts = []
    if c > 1e-12:
        ts.append((half - p[0]) / c)
    if c < -1e-12:
        ts.append((-half - p[0]) / c)
    if s > 1e-12:
        ts.append((half - p[1]) / s)
    if s < -1e-12:
        ts.append((-half - p[1]) / s)
    return min(ts)


def footprint_extent(yaw, direction):
    """Max over the footprint corners of their world offset from the axle along `direction`."""
    world = FOOT_CORNERS @ rot(yaw).T
    return float(np.max(world @ np.asarray(direction, float)))


def np_clipped_command(v, w):
    """Independent NumPy diff-drive: (v, w) -> wheels clipped -> (v, w)."""
    r, sep = 0.033, 0.287
    wmax = V_MAX / r
    left = np.clip((v - 0.5 * w * sep) / r, -wmax, wmax)
    right = np.clip((v + 0.5 * w * sep) / r, -wmax, wmax)
    return 0.5 * r * (left + right), r * (right - left) / sep


def drive(e, q, dq, v, w, n):
    """n control steps of e.phys from (q, dq) under (v, w); returns lists of qpos, qvel."""
    qs, dqs = [np.asarray(q)], [np.asarray(dq)]
    for _ in range(n):
        q, dq = e.phys(q, dq, jnp.float32(v), jnp.float32(w))
        qs.append(np.asarray(q))
        dqs.append(np.asarray(dq))
    return qs, dqs


BACKENDS = ("kinematic", "mjx")


def wall_pose(side, gap, yaw):
    """Pose whose footprint is `gap` m from the env1 wall on `side`."""
    d = {"east": (1, 0), "west": (-1, 0), "north": (0, 1), "south": (0, -1)}[side]
    ext = footprint_extent(yaw, d)
    axle = (HALF_ROOM - gap - ext) * np.array(d, float)
    return np.array([axle[0], axle[1], yaw])
