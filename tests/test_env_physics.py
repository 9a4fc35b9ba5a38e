"""Diff-drive motion and footprint crashes against hand-worked kinematics and geometry.

CPU, small batches; geometry and the shared compiled envs are in ``envcases``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax.sim import robot, sensors
from envcases import (BACKENDS, DT, FOOT_BACK, FOOT_FRONT, FOOT_SIDE, V_MAX, E, drive, footprint_extent,
                      np_clipped_command, wall_pose)


# --------------------------------------------------------------------------- 1. diff-drive


@pytest.mark.parametrize("backend", BACKENDS)
def test_forward_reaches_commanded_speed(backend):
    e = E("env1", physics=backend)
    assert e.env.physics.backend == backend
    v, w = robot.action_command(jnp.int32(0), e.env.config.action_table)
    np.testing.assert_allclose([float(v), float(w)], [V_MAX, 0.0], atol=1e-6)
    yaw0 = 0.7
    q0 = jnp.array([-0.5, -0.2, yaw0], jnp.float32)
    qs, dqs = drive(e, q0, jnp.zeros(3, jnp.float32), v, w, 4)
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
    v_np, w_np = np_clipped_command(*table[action])
    np.testing.assert_allclose([float(v), float(w)], [v_np, w_np], rtol=1e-5, atol=1e-6)
    assert (float(w) < 0) == (robot.ACTION_NAMES[action] == "turn_right")
    qs, dqs = drive(e, jnp.array([0.0, 0.0, 0.3], jnp.float32), jnp.zeros(3, jnp.float32), v, w, 5)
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
    v_np, w_np = np_clipped_command(0.26, 1.82)
    assert w_np < 1.0 and v_np < 0.2  # the clip really bites
    np.testing.assert_allclose([float(v), float(w)], [v_np, w_np], rtol=1e-5)
    qs, dqs = drive(e, jnp.zeros(3, jnp.float32), jnp.zeros(3, jnp.float32), v, w, 4)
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
    qs, dqs = drive(e, q0, dq0, 0.0, 0.0, 10)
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


# --------------------------------------------------------------------------- 4. crash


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
        assert bool(sensors.footprint_crash(spec, jnp.asarray(wall_pose(wall, gap, yaw), jnp.float32), margin)), gap
    for gap in (0.05, 0.02):
        assert not bool(sensors.footprint_crash(spec, jnp.asarray(wall_pose(wall, gap, yaw), jnp.float32), margin)), gap
    # The margin is honoured: 5 mm apart is no crash with margin 0.
    assert not bool(sensors.footprint_crash(spec, jnp.asarray(wall_pose(wall, 0.005, yaw), jnp.float32), 0.0))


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
        ext = footprint_extent(math.pi / 4, (1, 0))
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
    pose = wall_pose("east", 0.03, 0.0)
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
    s = e.act(e.state_at(wall_pose("east", 0.2, 0.0)), 0)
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
