"""Tests for rsprior_jax.sim and rsprior_jax.envs against hand-worked geometry and physics.

CPU, small batches. Compiled functions are cached per environment (`_E`) so each arena /
configuration is compiled once for the whole file.

Geometry used throughout (env1): square room, inner wall faces at x = +-1.5, y = +-1.5.
Robot frame origin = axle centre; footprint rectangle x in [-0.2045, 0.0765], y in
[-0.153, 0.153]; LiDAR at (-0.064, 0) and camera at (0.076, 0, 0.111) in the robot frame.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rsprior_jax import envs
from rsprior_jax.envs import rewards
from rsprior_jax.sim import robot, sensors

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


def _rot(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def _pose_with_lidar_at(lx, ly, yaw):
    """Robot pose whose LiDAR (offset rotates with the robot) sits at (lx, ly)."""
    xy = np.array([lx, ly]) - _rot(yaw) @ LIDAR_OFF
    return np.array([xy[0], xy[1], yaw])


def _square_range(p, phi, half=HALF_ROOM):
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


def _footprint_extent(yaw, direction):
    """Max over the footprint corners of their world offset from the axle along `direction`."""
    world = FOOT_CORNERS @ _rot(yaw).T
    return float(np.max(world @ np.asarray(direction, float)))


def _np_clipped_command(v, w):
    """Independent NumPy diff-drive: (v, w) -> wheels clipped -> (v, w)."""
    r, sep = 0.033, 0.287
    wmax = V_MAX / r
    left = np.clip((v - 0.5 * w * sep) / r, -wmax, wmax)
    right = np.clip((v + 0.5 * w * sep) / r, -wmax, wmax)
    return 0.5 * r * (left + right), r * (right - left) / sep


def _drive(e, q, dq, v, w, n):
    """n control steps of e.phys from (q, dq) under (v, w); returns lists of qpos, qvel."""
    qs, dqs = [np.asarray(q)], [np.asarray(dq)]
    for _ in range(n):
        q, dq = e.phys(q, dq, jnp.float32(v), jnp.float32(w))
        qs.append(np.asarray(q))
        dqs.append(np.asarray(dq))
    return qs, dqs


BACKENDS = ("kinematic", "mjx")


# --------------------------------------------------------------------------- 1. diff-drive


@pytest.mark.parametrize("backend", BACKENDS)
def test_forward_reaches_commanded_speed(backend):
    e = E("env1", physics=backend)
    assert e.env.physics.backend == backend
    v, w = robot.action_command(jnp.int32(0), e.env.config.action_table)
    np.testing.assert_allclose([float(v), float(w)], [V_MAX, 0.0], atol=1e-6)
    yaw0 = 0.7
    q0 = jnp.array([-0.5, -0.2, yaw0], jnp.float32)
    qs, dqs = _drive(e, q0, jnp.zeros(3, jnp.float32), v, w, 4)
    # Implicit velocity servo halves the error per 50 ms substep: first-step displacement
    # from rest is h * sum_k 0.26 (1 - 2^-k), k = 1..4.
    first = 0.05 * sum(V_MAX * (1 - 0.5 ** k) for k in range(1, 5))
    np.testing.assert_allclose(np.linalg.norm(qs[1][:2] - qs[0][:2]), first, atol=1e-5)
    speeds = [np.hypot(dq[0], dq[1]) for dq in dqs]
    assert speeds[1] > 0.9 * V_MAX
    for k in (2, 3, 4):
        assert abs(speeds[k] - V_MAX) < 2e-3, speeds
        step = qs[k] - qs[k - 1]
        assert abs(np.linalg.norm(step[:2]) - V_MAX * DT) < 0.02 * V_MAX * DT
        # Straight ahead along the heading, heading unchanged.
        np.testing.assert_allclose(math.atan2(step[1], step[0]), yaw0, atol=1e-4)
        np.testing.assert_allclose(qs[k][2], yaw0, atol=1e-6)
        np.testing.assert_allclose(math.atan2(dqs[k][1], dqs[k][0]), yaw0, atol=1e-4)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("action", [1, 2])
def test_turn_yaw_rate_matches_command(backend, action):
    e = E("env1", physics=backend)
    table = e.env.config.action_table
    v, w = robot.action_command(jnp.int32(action), table)
    v_np, w_np = _np_clipped_command(*table[action])
    np.testing.assert_allclose([float(v), float(w)], [v_np, w_np], rtol=1e-5, atol=1e-6)
    assert (float(w) < 0) == (robot.ACTION_NAMES[action] == "turn_right")
    qs, dqs = _drive(e, jnp.array([0.0, 0.0, 0.3], jnp.float32), jnp.zeros(3, jnp.float32), v, w, 5)
    for k in (3, 4, 5):
        np.testing.assert_allclose(dqs[k][2], w_np, atol=2e-3)
        np.testing.assert_allclose(qs[k][2] - qs[k - 1][2], w_np * DT, atol=2e-3)
        np.testing.assert_allclose(np.hypot(dqs[k][0], dqs[k][1]), v_np, rtol=0.03)


@pytest.mark.parametrize("backend", BACKENDS)
def test_clipped_command_through_physics(backend):
    """A turn that exceeds the wheel limit: the base follows the clipped (v, w)."""
    e = E("env1", physics=backend)
    table = ((0.26, 0.0), (0.26, -1.82), (0.26, 1.82))
    v, w = robot.action_command(jnp.int32(2), table)
    v_np, w_np = _np_clipped_command(0.26, 1.82)
    assert w_np < 1.0 and v_np < 0.2  # the clip really bites
    np.testing.assert_allclose([float(v), float(w)], [v_np, w_np], rtol=1e-5)
    qs, dqs = _drive(e, jnp.zeros(3, jnp.float32), jnp.zeros(3, jnp.float32), v, w, 4)
    np.testing.assert_allclose(dqs[4][2], w_np, atol=2e-3)
    np.testing.assert_allclose(np.hypot(dqs[4][0], dqs[4][1]), v_np, rtol=0.03)


def test_wheel_speed_clipping():
    wmax = V_MAX / 0.033
    np.testing.assert_allclose(robot.MAX_WHEEL_SPEED, wmax, rtol=1e-6)
    left, right = robot.wheel_speeds(jnp.float32(0.5), jnp.float32(0.0))  # 15 rad/s asked
    np.testing.assert_allclose([float(left), float(right)], [wmax, wmax], rtol=1e-6)
    left, right = robot.wheel_speeds(jnp.float32(-0.5), jnp.float32(0.0))
    np.testing.assert_allclose([float(left), float(right)], [-wmax, -wmax], rtol=1e-6)
    left, right = robot.wheel_speeds(jnp.float32(0.0), jnp.float32(4.0))  # spin in place
    np.testing.assert_allclose([float(left), float(right)], [-wmax, wmax], rtol=1e-6)
    # Within limits: untouched.
    left, right = robot.wheel_speeds(jnp.float32(0.1), jnp.float32(0.5))
    np.testing.assert_allclose([float(left), float(right)],
                               [(0.1 - 0.25 * 0.287) / 0.033, (0.1 + 0.25 * 0.287) / 0.033], rtol=1e-5)
    # Through action_command: a too-fast forward command becomes the max speed.
    v, w = robot.action_command(jnp.int32(0), ((0.5, 0.0), (0.0, -3.0), (0.0, 3.0)))
    np.testing.assert_allclose([float(v), float(w)], [V_MAX, 0.0], atol=1e-6)
    v, w = robot.action_command(jnp.int32(2), ((0.5, 0.0), (0.0, -3.0), (0.0, 3.0)))
    np.testing.assert_allclose([float(v), float(w)], [0.0, 2 * V_MAX / 0.287], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_command_no_drift(backend):
    e = E("env1", physics=backend)
    q0 = jnp.array([0.3, -0.4, 1.1], jnp.float32)
    dq0 = jnp.zeros(3, jnp.float32)
    if backend == "kinematic":  # the plain (un-jitted) call too
        q, dq = e.env.physics.step(q0, dq0, 0.0, 0.0)
        np.testing.assert_allclose(q, q0, atol=1e-7)
        np.testing.assert_allclose(dq, 0.0, atol=1e-7)
    qs, dqs = _drive(e, q0, dq0, 0.0, 0.0, 10)
    np.testing.assert_allclose(qs[-1], q0, atol=1e-7)
    np.testing.assert_allclose(dqs[-1], 0.0, atol=1e-7)


def test_backends_agree_over_mixed_actions():
    ek, em = E("env1", physics="kinematic"), E("env1", physics="mjx")
    table = ek.env.config.action_table
    actions = [0, 0, 1, 1, 1, 0, 2, 2, 0, 0, 1, 2, 2, 2, 0, 1, 0, 0, 2, 1, 0, 1]
    qk = qm = jnp.array([-0.8, 0.3, -2.5], jnp.float32)
    dqk = dqm = jnp.zeros(3, jnp.float32)
    for a in actions:
        v, w = robot.action_command(jnp.int32(a), table)
        qk, dqk = ek.phys(qk, dqk, v, w)
        qm, dqm = em.phys(qm, dqm, v, w)
        np.testing.assert_allclose(qk, qm, atol=1e-4)
        np.testing.assert_allclose(dqk, dqm, atol=1e-4)
    # The trajectory did go somewhere (so agreement is not trivial).
    assert np.linalg.norm(np.asarray(qk[:2]) - [-0.8, 0.3]) > 0.3


# --------------------------------------------------------------------------- 2. LiDAR


def test_lidar_room_centre():
    e = E("env1")
    assert e.env.config.n_beams == 360
    for yaw in (0.0, 0.3, -2.0):
        r = e.lidar(_pose_with_lidar_at(0.0, 0.0, yaw))
        assert r.shape == (360,) and r.dtype == np.float32
        if yaw == 0.0:
            for k in (0, 90, 180, 270):
                assert abs(r[k] - 1.5) < 0.01, (k, r[k])
            for k in (45, 135, 225, 315):
                assert abs(r[k] - 1.5 * math.sqrt(2)) < 0.01, (k, r[k])
        for k in range(0, 360, 15):
            assert abs(r[k] - _square_range((0, 0), yaw + 2 * math.pi * k / 360)) < 0.01, (yaw, k)


@pytest.mark.parametrize("pose", [(0.4, -0.3, 2.2), (-0.9, 0.6, -0.7), (1.1, 1.0, 3.0)])
def test_lidar_off_centre_rotated(pose):
    e = E("env1")
    r = e.lidar(pose)
    lidar_xy = np.array(pose[:2]) + _rot(pose[2]) @ LIDAR_OFF
    for k in (0, 37, 90, 133, 180, 200, 271, 315, 359):
        expected = min(_square_range(lidar_xy, pose[2] + 2 * math.pi * k / 360), 3.5)
        assert abs(r[k] - expected) < 0.01, (k, r[k], expected)


def test_lidar_40_beams_and_max_range_clip():
    e = E("env1", n_beams=40)
    # LiDAR at (-1.2, -1.2), facing east: beam 5 (45 deg) sees the far corner 2.7*sqrt(2) > 3.5.
    pose = _pose_with_lidar_at(-1.2, -1.2, 0.0)
    r = e.lidar(pose)
    assert r.shape == (40,)
    assert r[5] == pytest.approx(3.5, abs=1e-6)
    assert np.all(r <= 3.5)
    for k, expected in ((0, 2.7), (10, 2.7), (20, 0.3), (30, 0.3)):
        assert abs(r[k] - expected) < 0.01, (k, r[k])
    for k in range(40):
        expected = min(_square_range((-1.2, -1.2), 2 * math.pi * k / 40), 3.5)
        assert abs(r[k] - expected) < 0.01, (k, r[k], expected)
    # The observation spec follows the option.
    assert e.env.observation_spec()["lidar"].shape == (40,)


def test_lidar_min_range_clip():
    e = E("env1", n_beams=40)
    r = e.lidar(_pose_with_lidar_at(1.45, 0.0, 0.0))  # 5 cm from the east wall
    assert r[0] == pytest.approx(0.12, abs=1e-6)
    assert np.all(r >= 0.12)


def test_lidar_obstacle_env3():
    e = E("env3", n_beams=40)
    # Obstacle box x in [-0.1, 0.3], y in [-0.3, 0.3].
    r = e.lidar(_pose_with_lidar_at(-1.0, 0.0, 0.0))
    assert abs(r[0] - 0.9) < 0.01
    assert abs(r[20] - 0.5) < 0.01  # west wall behind
    r = e.lidar(_pose_with_lidar_at(0.1, -1.0, math.pi / 2))  # south of it, facing north
    assert abs(r[0] - 0.7) < 0.01
    assert abs(r[20] - 0.5) < 0.01


def test_lidar_noise():
    clean, noisy = E("env1", n_beams=40), E("env1", n_beams=40, lidar_noise_std=0.05)
    pose = _pose_with_lidar_at(1.2, 1.1, 0.0)  # far corner beyond 3.5 m
    r0 = clean.lidar(pose)
    diffs, mins, maxs = [], [], []
    for i in range(8):
        r = noisy.lidar(pose, jax.random.PRNGKey(i))
        assert np.all(np.isfinite(r))
        assert r.min() >= 0.12 and r.max() <= 3.5
        mins.append(r.min())
        maxs.append(r.max())
        inside = (r0 > 0.35) & (r0 < 3.2)
        diffs.append((r - r0)[inside])
    d = np.concatenate(diffs)
    assert np.mean(np.abs(d)) > 0.01  # readings change
    assert 0.035 < np.std(d) < 0.065  # at the requested std
    assert abs(np.mean(d)) < 0.02
    assert max(maxs) == pytest.approx(3.5)  # beams beyond range still read the clip
    # Different keys -> different noise; same key -> same noise.
    a = noisy.lidar(pose, jax.random.PRNGKey(1))
    b = noisy.lidar(pose, jax.random.PRNGKey(2))
    assert not np.array_equal(a, b)
    np.testing.assert_array_equal(a, noisy.lidar(pose, jax.random.PRNGKey(1)))


# --------------------------------------------------------------------------- 3. camera


def _centre(img):
    return img[11:13, 15:17].reshape(-1, 3).astype(float).mean(0)


@pytest.mark.parametrize("yaw,colour", [(0.0, "red"), (math.pi / 2, "green"), (math.pi, "blue"),
                                        (-math.pi / 2, "yellow")])
def test_camera_sees_wall_colour(yaw, colour):
    e = E("env1")
    img = e.camera((0.0, 0.0, yaw))
    assert img.shape == (24, 32, 3) and img.dtype == np.uint8
    r, g, b = _centre(img)
    if colour == "red":
        assert r > 80 and r > 3 * g and r > 3 * b
    elif colour == "green":
        assert g > 80 and g > 2.5 * r and g > 2.5 * b
    elif colour == "blue":
        assert b > 80 and b > 2.5 * r and b > 2.5 * g
    else:
        assert r > 80 and g > 80 and r > 4 * b and g > 4 * b


def test_camera_orientation():
    e = E("env1")
    img = e.camera((0.0, 0.0, math.pi / 4)).astype(float)  # facing the north-east corner
    left, right = img[12, 0], img[12, 31]
    assert left[1] > 2 * left[0] and left[1] > 2 * left[2]  # left of the image: north (green)
    assert right[0] > 3 * right[1] and right[0] > 3 * right[2]  # right: east (red)
    top, bottom = img[0, 16], img[23, 16]
    np.testing.assert_allclose(top, np.round(np.array(sensors.BACKGROUND_RGB) * 255), atol=1)  # over the wall
    assert np.ptp(bottom) < 15 and bottom.mean() > 60  # grey floor below


def test_camera_lights_off():
    e = E("env1")
    s_on = e.reset(KEY)
    s_off = e.reset(KEY, lights_off=True)
    on, off = np.asarray(s_on.obs["camera"]), np.asarray(s_off.obs["camera"])
    assert off.shape == (24, 32, 3) and off.dtype == np.uint8
    assert on.max() > 100
    assert off.max() < 15
    assert bool(s_off.lights_off) and not bool(s_on.lights_off)
    # The LiDAR does not care about the light.
    np.testing.assert_array_equal(s_on.obs["lidar"], s_off.obs["lidar"])
    # Stays dark over steps.
    s = s_off
    for _ in range(3):
        s = e.act(s, 2)
        assert np.asarray(s.obs["camera"]).max() < 15
        assert np.asarray(s.next_obs["camera"]).max() < 15


# --------------------------------------------------------------------------- 4. crash


def _wall_pose(side, gap, yaw):
    """Pose whose footprint is `gap` m from the env1 wall on `side`."""
    d = {"east": (1, 0), "west": (-1, 0), "north": (0, 1), "south": (0, -1)}[side]
    ext = _footprint_extent(yaw, d)
    axle = (HALF_ROOM - gap - ext) * np.array(d, float)
    return np.array([axle[0], axle[1], yaw])


CRASH_CASES = [  # (wall, yaw, which part of the footprint faces it)
    ("east", 0.0, "front"), ("west", 0.0, "back"), ("north", 0.0, "side"), ("south", 0.0, "side"),
    ("west", math.pi, "front"), ("north", -math.pi / 2, "back"),
    ("east", math.pi / 4, "corner"), ("north", math.pi / 4, "corner"), ("south", -3 * math.pi / 4, "corner"),
]


@pytest.mark.parametrize("wall,yaw,part", CRASH_CASES)
def test_footprint_crash_walls(wall, yaw, part):
    e = E("env1")
    spec, margin = e.env.spec, e.env.config.crash_margin
    np.testing.assert_allclose(spec.footprint_offset, [-0.064, 0.0], atol=1e-6)
    np.testing.assert_allclose(spec.footprint_half, [0.1405, 0.153], atol=1e-6)
    for gap in (0.0, 0.002, 0.005, -0.01):
        assert bool(sensors.footprint_crash(spec, jnp.asarray(_wall_pose(wall, gap, yaw), jnp.float32), margin)), gap
    for gap in (0.05, 0.02):
        assert not bool(sensors.footprint_crash(spec, jnp.asarray(_wall_pose(wall, gap, yaw), jnp.float32), margin)), gap
    # The margin is honoured: 5 mm apart is no crash with margin 0.
    assert not bool(sensors.footprint_crash(spec, jnp.asarray(_wall_pose(wall, 0.005, yaw), jnp.float32), 0.0))


def test_footprint_crash_room_centre_and_env3_obstacle():
    e1, e3 = E("env1"), E("env3")
    m = e1.env.config.crash_margin
    assert not bool(sensors.footprint_crash(e1.env.spec, jnp.zeros(3, jnp.float32), m))
    spec = e3.env.spec
    assert bool(sensors.footprint_crash(spec, jnp.array([0.1, 0.0, 0.0], jnp.float32), m))  # inside it
    # Obstacle box x in [-0.1, 0.3], y in [-0.3, 0.3].
    cases = []
    for gap in (0.0, 0.004, 0.05):
        cases += [((-0.1 - gap - FOOT_FRONT, 0.0, 0.0), gap),  # front towards its west face
                  ((0.3 + gap - FOOT_BACK, 0.0, 0.0), gap),  # back towards its east face
                  ((0.1, -0.3 - gap - FOOT_SIDE, 0.0), gap),  # left side towards its south face
                  ((0.1, 0.3 + gap + FOOT_SIDE, 0.0), gap)]  # right side towards its north face
        ext = _footprint_extent(math.pi / 4, (1, 0))
        cases.append(((-0.1 - gap - ext, 0.0, math.pi / 4), gap))  # rotated corner to its west face
    for pose, gap in cases:
        crashed = bool(sensors.footprint_crash(spec, jnp.asarray(pose, jnp.float32), m))
        assert crashed == (gap <= 0.005), (pose, gap)
        # env1 has no obstacle there.
        assert not bool(sensors.footprint_crash(e1.env.spec, jnp.asarray(pose, jnp.float32), m))


def test_crash_through_step():
    e = E("env1")
    c = e.env.config
    # Facing the east wall, 3 cm away: the first forward step (~4 cm) hits it.
    pose = _wall_pose("east", 0.03, 0.0)
    assert not bool(sensors.footprint_crash(e.env.spec, jnp.asarray(pose, jnp.float32), c.crash_margin))
    s = e.act(e.state_at(pose), 0)
    assert bool(s.info["crashed"]) and bool(s.terminated) and not bool(s.truncated)
    assert not bool(s.info["reached"])
    assert float(s.reward) == c.r_crashed
    assert float(s.info["next_pose"][0]) > pose[0] + 0.03
    # Auto-reset to the start region.
    assert abs(float(s.qpos[0]) + 0.9) <= 0.3 + 1e-6 and abs(float(s.qpos[1])) <= 0.8 + 1e-6
    assert int(s.step_count) == 0
    # 20 cm away: no crash, shaped reward.
    s = e.act(e.state_at(_wall_pose("east", 0.2, 0.0)), 0)
    assert not bool(s.info["crashed"]) and not bool(s.terminated)
    assert float(s.reward) != c.r_crashed and float(s.reward) < 0
    # env3: driving into the obstacle.
    e3 = E("env3")
    pose = (-0.1 - 0.02 - FOOT_FRONT, 0.1, 0.0)
    s = e3.act(e3.state_at(pose), 0)
    assert bool(s.info["crashed"]) and bool(s.terminated) and float(s.reward) == e3.env.config.r_crashed
    # Turning instead, 8 cm away (the turn swings the front corner ~3 cm nearer): no crash.
    s = e3.act(e3.state_at((-0.1 - 0.08 - FOOT_FRONT, 0.1, 0.0)), 2)
    assert not bool(s.info["crashed"]) and not bool(s.terminated)


# --------------------------------------------------------------------------- 5. rewards


def test_shaped_reward_values():
    kw = dict(r_reached=20.0, r_crashed=-30.0, eta_distance=0.15, eta_orientation=0.3)
    f = lambda *a: float(rewards.shaped_reward(*a, **kw))
    no, yes = jnp.bool_(False), jnp.bool_(True)
    for d in (0.0, 0.25, 1.0, 2.5):
        assert f("distance", d, 0.7, no, no) == pytest.approx(1 - math.exp(0.15 * d), abs=1e-6)
    for th in (0.0, 0.5, -0.5, -3.0):
        assert f("orientation", 1.3, th, no, no) == pytest.approx(1 - math.exp(0.3 * abs(th)), abs=1e-6)
    assert f("distance", 2.0, 0.0, no, no) < f("distance", 1.0, 0.0, no, no) < 0
    for kind in rewards.REWARD_KINDS:
        assert f(kind, 0.1, 0.2, yes, no) == 20.0
        assert f(kind, 1.0, 0.2, no, yes) == -30.0
    assert rewards.shaped_reward("distance", 1.0, 0.0, no, no, **kw).dtype == jnp.float32
    with pytest.raises(ValueError, match="foo"):
        rewards.shaped_reward("foo", 1.0, 0.0, no, no, **kw)


FIRST_STEP = 0.05 * sum(V_MAX * (1 - 0.5 ** k) for k in range(1, 5))  # forward, from rest


def test_distance_reward_through_step():
    e = E("env1")
    c = e.env.config
    target = np.asarray(e.env.spec.targets[0])
    np.testing.assert_allclose(target, [1.0, 0.0])
    for d_after, reached in ((1.3, False), (0.5, False), (0.21, False), (0.19, True), (0.1, True)):
        pose = (target[0] - d_after - FIRST_STEP, 0.0, 0.0)
        s = e.act(e.state_at(pose), 0)
        next_pose = np.asarray(s.info["next_pose"])
        np.testing.assert_allclose(next_pose, [target[0] - d_after, 0.0, 0.0], atol=1e-5)
        assert bool(s.info["reached"]) == reached and bool(s.terminated) == reached
        assert not bool(s.info["crashed"])
        if reached:
            assert float(s.reward) == c.r_reached
        else:
            assert float(s.reward) == pytest.approx(1 - math.exp(c.eta_distance * d_after), abs=2e-6)
            assert float(s.info["distance"]) == pytest.approx(d_after, abs=1e-5)
    # Off-axis pose: reward from the Euclidean distance of the pose the action led to.
    s = e.act(e.state_at((-0.3, 0.7, 2.0)), 1)
    d = np.linalg.norm(np.asarray(s.info["next_pose"][:2]) - target)
    assert float(s.reward) == pytest.approx(1 - math.exp(c.eta_distance * d), abs=2e-6)


def test_orientation_reward_through_step():
    e = E("env1", reward="orientation")
    c = e.env.config
    target = np.asarray(e.env.spec.targets[0])
    for pose, action in (((0.0, 0.5, 0.4), 0), ((-0.8, -0.6, 2.5), 1), ((0.2, 0.3, -2.9), 2)):
        s = e.act(e.state_at(pose), action)
        x, y, yaw = np.asarray(s.info["next_pose"], float)
        bearing = math.atan2(target[1] - y, target[0] - x)
        err = (bearing - yaw + math.pi) % (2 * math.pi) - math.pi
        assert float(s.info["heading_error"]) == pytest.approx(err, abs=1e-5)
        assert float(s.reward) == pytest.approx(1 - math.exp(c.eta_orientation * abs(err)), abs=1e-5)
    # Reached and crashed terminal values are the same for this shaping.
    s = e.act(e.state_at((target[0] - 0.1 - FIRST_STEP, 0.0, 0.0)), 0)
    assert float(s.reward) == c.r_reached and bool(s.info["reached"])
    s = e.act(e.state_at(_wall_pose("north", 0.0, math.pi / 2)), 0)
    assert float(s.reward) == c.r_crashed and bool(s.info["crashed"])


# --------------------------------------------------------------------------- 6. long random run


def test_no_nan_long_random_run():
    e = E("env3", max_steps=40, lidar_noise_std=0.01)
    env = e.env
    n_envs, n_steps = 8, 130
    step = jax.vmap(env.step)

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        s0 = jax.vmap(env.reset)(jax.random.split(k0, n_envs))

        def body(s, k):
            a = jax.random.randint(k, (n_envs,), 0, env.num_actions)
            n = step(s, a)
            out = dict(pose=n.info["pose"], next_pose=n.info["next_pose"], qpos=n.qpos, reward=n.reward,
                       done=n.terminated | n.truncated, crashed=n.info["crashed"], truncated=n.truncated,
                       ret=n.info["episode_return"], length=n.info["episode_length"], count=n.step_count,
                       lidar_min=jnp.minimum(n.obs["lidar"].min(-1), n.next_obs["lidar"].min(-1)),
                       lidar_max=jnp.maximum(n.obs["lidar"].max(-1), n.next_obs["lidar"].max(-1)),
                       lidar_finite=jnp.all(jnp.isfinite(n.obs["lidar"]), -1) & jnp.all(jnp.isfinite(n.next_obs["lidar"]), -1),
                       distance=n.info["distance"], heading=n.info["heading_error"],
                       start_crash=jax.vmap(lambda p: sensors.footprint_crash(env.spec, p, env.config.crash_margin))(n.qpos))
            return n, out

        return jax.lax.scan(body, s0, jax.random.split(k1, n_steps))

    final, tr = run(jax.random.PRNGKey(3))
    tr = jax.tree.map(np.asarray, tr)
    assert n_envs * n_steps >= 1000
    for k in ("pose", "next_pose", "qpos", "reward", "ret", "distance", "heading"):
        assert np.all(np.isfinite(tr[k])), k
    assert np.all(tr["lidar_finite"])
    assert tr["lidar_min"].min() >= 0.12 and tr["lidar_max"].max() <= 3.5
    assert final.obs["camera"].dtype == jnp.uint8 and final.obs["camera"].shape == (n_envs, 24, 32, 3)
    assert np.all(np.abs(tr["next_pose"][..., :2]) < HALF_ROOM)
    assert np.all(np.abs(tr["pose"][..., 2]) <= math.pi + 1e-6)
    np.testing.assert_array_equal(tr["pose"], tr["qpos"])
    assert not np.any(tr["start_crash"])  # the state the agent acts on is never inside a wall
    assert np.all((tr["reward"] >= env.config.r_crashed) & (tr["reward"] <= 20.0))
    assert np.all(tr["distance"] >= 0) and np.all(np.abs(tr["heading"]) <= math.pi + 1e-6)
    assert np.all((tr["count"] >= 0) & (tr["count"] < 40))
    # The run had both crashes and truncations, so auto-reset was exercised.
    assert tr["crashed"].any() and tr["truncated"].any()
    # Episode bookkeeping: return and length restart with every episode.
    ret = np.zeros(n_envs)
    length = np.zeros(n_envs, int)
    for t in range(n_steps):
        ret += tr["reward"][t]
        length += 1
        np.testing.assert_allclose(tr["ret"][t], ret, rtol=1e-5, atol=1e-4)
        np.testing.assert_array_equal(tr["length"][t], length)
        ret[tr["done"][t]] = 0.0
        length[tr["done"][t]] = 0


# --------------------------------------------------------------------------- 7. auto-reset


def test_truncation_and_auto_reset():
    e = E("env1", max_steps=5)
    env = e.env
    s = e.state_at((0.0, 0.2, 0.5), jax.random.PRNGKey(7))
    prev = s
    for t in range(1, 6):
        prev = s
        s = e.act(s, 2 if t % 2 else 0)
        assert not bool(s.terminated)
        if t < 5:
            assert not bool(s.truncated) and int(s.step_count) == t
    assert bool(s.truncated) and not bool(s.terminated)
    assert int(s.step_count) == 0
    assert int(s.info["episode_length"]) == 5
    # next_pose: where the 5th action led (recomputed here); pose: the fresh start.
    v, w = robot.action_command(jnp.int32(2), env.config.action_table)
    q, _ = e.phys(prev.qpos, prev.qvel, v, w)
    q = np.array(q)
    q[2] = (q[2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(s.info["next_pose"], q, atol=1e-5)
    pose = np.asarray(s.info["pose"])
    np.testing.assert_array_equal(pose, s.qpos)
    assert abs(pose[0] - (-0.9)) <= 0.3 + 1e-6 and abs(pose[1]) <= 0.8 + 1e-6
    assert np.linalg.norm(pose[:2] - np.asarray(s.info["next_pose"][:2])) > 0.1
    np.testing.assert_array_equal(s.qvel, 0.0)
    # obs belongs to the new start, next_obs to the pre-reset pose.
    assert not np.array_equal(s.obs["lidar"], s.next_obs["lidar"])
    assert not np.array_equal(s.obs["camera"], s.next_obs["camera"])
    np.testing.assert_allclose(s.next_obs["lidar"], e.lidar(s.info["next_pose"]), atol=1e-5)
    np.testing.assert_allclose(s.obs["lidar"], e.lidar(pose), atol=1e-5)
    np.testing.assert_allclose(s.info["distance"], np.linalg.norm(np.asarray(s.target) - pose[:2]), atol=1e-5)
    # The next episode starts counting afresh.
    r5 = float(s.info["episode_return"])
    s6 = e.act(s, 0)
    assert int(s6.step_count) == 1 and not bool(s6.truncated)
    assert int(s6.info["episode_length"]) == 1
    assert float(s6.info["episode_return"]) == pytest.approx(float(s6.reward), abs=1e-6), (r5, float(s6.reward))


# --------------------------------------------------------------------------- 8. registry / errors


@pytest.mark.parametrize("name", envs.names())
def test_every_registered_env_makes_jits_steps(name):
    e = E(name)
    env = e.env
    assert env.num_actions == 3
    s = e.breset(jax.random.split(jax.random.PRNGKey(1), 2))
    assert s.qpos.shape == (2, 3)
    traces0 = e.traces
    for a in ([0, 1], [2, 0], [1, 1]):
        s = e.bstep(s, jnp.asarray(a, jnp.int32))
    assert e.traces == 1
    assert s.obs["camera"].shape == (2, 24, 32, 3) and s.obs["camera"].dtype == jnp.uint8
    assert s.obs["lidar"].shape == (2, 360) and s.obs["lidar"].dtype == jnp.float32
    assert s.reward.shape == (2,) and s.target.shape == (2, 2)
    for leaf in jax.tree.leaves(s):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.all(np.isfinite(np.asarray(leaf)))
    assert env.spec.num_targets == (2 if name == "env1_two_targets" else 1)


def test_make_unknown_name():
    with pytest.raises(ValueError, match="env_does_not_exist"):
        envs.make("env_does_not_exist")


def test_make_missing_file(tmp_path):
    path = str(tmp_path / "nope" / "arena.xml")
    with pytest.raises(ValueError) as ei:
        envs.make(path)
    assert path in str(ei.value)


def test_make_malformed_xml(tmp_path):
    path = tmp_path / "broken.xml"
    path.write_text("<mujoco><worldbody><geom type='box' size='1 1 1'></worldbody></mujoco>")
    with pytest.raises(Exception) as mj:
        mujoco.MjModel.from_xml_path(str(path))
    with pytest.raises(ValueError) as ei:
        envs.make(str(path))
    msg = str(ei.value)
    assert str(path) in msg
    assert str(mj.value).strip() and str(mj.value).strip() in msg


def _arena_xml(start=True, target=True):
    sites = ""
    if start:
        sites += '<site name="start" type="box" pos="-0.5 0 0.002" size="0.2 0.2 0.001"/>'
    if target:
        sites += '<site name="target" pos="0.5 0 0.002" size="0.1"/>'
    return f"""<mujoco model="tmp_arena">
  <include file="{WAFFLE_XML}"/>
  <option timestep="0.05" integrator="implicitfast" gravity="0 0 0"><flag contact="disable"/></option>
  <worldbody>
    <geom name="wall_east" type="box" pos="1.55 0 0.25" size="0.05 1.55 0.25" group="0" contype="0" conaffinity="0"/>
    <geom name="wall_west" type="box" pos="-1.55 0 0.25" size="0.05 1.55 0.25" group="0" contype="0" conaffinity="0"/>
    {sites}
  </worldbody>
</mujoco>"""


def test_make_tmp_arena_and_missing_sites(tmp_path):
    good = tmp_path / "good.xml"
    good.write_text(_arena_xml())
    env = envs.make(str(good), n_beams=8)  # the positive control: the file itself is fine
    assert env.name == "good" and env.num_targets == 1
    np.testing.assert_allclose(env.spec.targets, [[0.5, 0.0]])
    np.testing.assert_allclose(env.spec.start_center, [-0.5, 0.0])
    for what, kw in (("target", dict(target=False)), ("start", dict(start=False))):
        p = tmp_path / f"no_{what}.xml"
        p.write_text(_arena_xml(**kw))
        with pytest.raises(ValueError) as ei:
            envs.make(str(p))
        msg = str(ei.value)
        assert f"'{what}'" in msg and str(p) in msg, msg


@pytest.mark.parametrize("overrides,word", [
    (dict(no_such_option=1), "no_such_option"),
    (dict(n_beams=0), "n_beams"),
    (dict(n_beams=2.5), "n_beams"),
    (dict(reward="foo"), "reward"),
    (dict(physics="warp"), "physics"),
    (dict(lidar_noise_std=-0.1), "lidar_noise_std"),
    (dict(action_table=((0.1, 0.0),)), "action_table"),
])
def test_make_bad_overrides(overrides, word):
    with pytest.raises(ValueError, match=word):
        envs.make("env1", **overrides)


# --------------------------------------------------------------------------- 9. compiles once


@pytest.mark.parametrize("backend", BACKENDS)
def test_vmapped_step_compiles_once(backend):
    e = E("env1", physics=backend)
    traces0 = e.traces
    s = e.breset(jax.random.split(jax.random.PRNGKey(5), 2))
    for a in ([0, 1], [2, 2], [1, 0], [0, 0]):
        s = e.bstep(s, jnp.asarray(a, jnp.int32))
        jax.block_until_ready(s)
    # Output state fed back in as input must not retrace (no dtype / weak-type drift).
    assert e.traces - traces0 == (0 if traces0 else 1)
    assert e.traces == 1


# --------------------------------------------------------------------------- 10. seeds


def test_seeds_reproduce():
    e = E("env1")
    a, b = e.reset(jax.random.PRNGKey(11)), e.reset(jax.random.PRNGKey(11))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    c = e.reset(jax.random.PRNGKey(12))
    assert not np.array_equal(a.qpos, c.qpos)
    # Same key, same actions -> the same trajectory.
    for act in (0, 1, 2):
        a, b = e.act(a, act), e.act(b, act)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(x, y)
    # A batch of keys -> distinct start poses, all in the start region with yaw in [-pi, pi].
    s = e.breset(jax.random.split(jax.random.PRNGKey(13), 2))
    s2 = e.breset(jax.random.split(jax.random.PRNGKey(14), 2))
    q = np.concatenate([np.asarray(s.qpos), np.asarray(s2.qpos)])
    assert len({tuple(r) for r in q}) == 4
    assert np.all(np.abs(q[:, 0] + 0.9) <= 0.3 + 1e-6) and np.all(np.abs(q[:, 1]) <= 0.8 + 1e-6)
    assert np.all(np.abs(q[:, 2]) <= math.pi)


@pytest.mark.parametrize("reset_fraction", [1 / 16, 1 / 32])
def test_step_batch_equals_vmapped_step(reset_fraction):
    """Observing only the envs that restarted gives exactly vmap(step): with staggered episode
    ends (few restarts per step: the gathered path) and with every episode ending at once (the
    fallback that observes all)."""
    env = envs.make("env1", n_beams=40, max_steps=40)
    n = 32
    a = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    a = a.replace(step_count=jax.random.randint(jax.random.PRNGKey(2), (n,), 0, 40))  # staggered ends
    b = a
    vstep = jax.jit(jax.vmap(env.step))
    bstep = jax.jit(lambda s, act: env.step_batch(s, act, reset_fraction=reset_fraction))
    key, restarts = jax.random.PRNGKey(1), []
    for t in range(30):
        if t == 20:  # every episode ends on the next step
            a = a.replace(step_count=jnp.full(n, 39))
            b = b.replace(step_count=jnp.full(n, 39))
        key, k = jax.random.split(key)
        act = jax.random.randint(k, (n,), 0, env.num_actions)
        a, b = vstep(a, act), bstep(b, act)
        restarts.append(int(jnp.sum(a.terminated | a.truncated)))
        same = jax.tree_util.tree_map(lambda x, y: bool(jnp.array_equal(x, y)), a, b)
        assert all(jax.tree_util.tree_leaves(same)), same
    m = math.ceil(reset_fraction * n)
    assert max(restarts) == n and any(0 < r <= m for r in restarts)
