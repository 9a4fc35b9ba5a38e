"""Rewards, long random runs, truncation and auto-reset, compile-once, seeds, step_batch.

CPU, small batches; geometry and the shared compiled envs are in ``envcases``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import envs
from rsprior_jax.envs import rewards
from rsprior_jax.sim import robot, sensors
from envcases import BACKENDS, HALF_ROOM, V_MAX, E, wall_pose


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


FIRST_STEP = 0.05 * sum(V_MAX * (1 - 0.5**k) for k in range(1, 5))  # forward, from rest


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
    s = e.act(e.state_at(wall_pose("north", 0.0, math.pi / 2)), 0)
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
            out = dict(
                pose=n.info["pose"],
                next_pose=n.info["next_pose"],
                qpos=n.qpos,
                reward=n.reward,
                done=n.terminated | n.truncated,
                crashed=n.info["crashed"],
                truncated=n.truncated,
                ret=n.info["episode_return"],
                length=n.info["episode_length"],
                count=n.step_count,
                lidar_min=jnp.minimum(n.obs["lidar"].min(-1), n.next_obs["lidar"].min(-1)),
                lidar_max=jnp.maximum(n.obs["lidar"].max(-1), n.next_obs["lidar"].max(-1)),
                lidar_finite=jnp.all(jnp.isfinite(n.obs["lidar"]), -1) & jnp.all(jnp.isfinite(n.next_obs["lidar"]), -1),
                distance=n.info["distance"],
                heading=n.info["heading_error"],
                start_crash=jax.vmap(lambda p: sensors.footprint_crash(env.spec, p, env.config.crash_margin))(n.qpos),
            )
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
