"""The sequential CPU-MuJoCo baseline reproduces the batched JAX env (sensors, physics, step)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import envs
from rsprior_jax.drivers.baseline import SequentialLearner, SequentialNavEnv, run_sequential
from rsprior_jax.sim import robot

ENVS = ("env1", "env4")


def _poses(spec, n, seed=0):
    rng = np.random.default_rng(seed)
    xy = spec.start_center + spec.start_half * rng.uniform(-1, 1, (n, 2))
    return np.concatenate([xy, rng.uniform(-np.pi, np.pi, (n, 1))], -1).astype(np.float32)


@pytest.mark.parametrize("name", ENVS)
def test_jax_box_normals_are_face_normals(name):
    """The shipped ``RayScene.normal`` gives a wall's face normal (not +-z) at a point on the face."""
    env = envs.make(name)
    spec, model = env.spec, env.spec.model
    walls = [i for i in range(model.ngeom) if model.geom_group[i] == 0 and model.geom_bodyid[i] != spec.robot_body]
    assert walls
    for g in walls:
        pos, mat, size = (np.asarray(a[g]) for a in (env.scene.geom_pos, env.scene.geom_mat, env.scene.geom_size))
        for axis in range(2):  # the +x and +y faces' centres, seen from outside
            point = pos + mat @ (np.eye(3)[axis] * size[axis])
            n = env.scene.normal(jnp.array([g]), jnp.asarray(point[None]), jnp.asarray(-mat[:, axis][None]))
            np.testing.assert_allclose(np.asarray(n[0]), mat[:, axis], atol=1e-5)


def _compare_camera(env, seq, poses):
    observe = jax.jit(env.observe)
    for pose in poses:
        for lights_off in (False, True):
            want = np.asarray(observe(jnp.asarray(pose), jnp.asarray(lights_off), None)["camera"]).astype(int)
            got = seq.camera(pose, lights_off)
            assert got.shape == want.shape and got.dtype == np.uint8
            np.testing.assert_array_less(np.abs(got.astype(int) - want), 3)


@pytest.mark.parametrize("name", ENVS)
def test_lidar_matches_jax(name):
    env, seq = envs.make(name), SequentialNavEnv(name)
    observe = jax.jit(env.observe)
    for pose in _poses(env.spec, 4):
        want = np.asarray(observe(jnp.asarray(pose), jnp.asarray(False), None)["lidar"])
        got = seq.lidar(pose)
        assert got.dtype == np.float32 and got.shape == (env.config.n_beams,)
        np.testing.assert_allclose(got, want, atol=1e-4)


@pytest.mark.parametrize("name", ENVS)
def test_camera_matches_jax(name):
    """The shipped env's camera (its own ``RayScene.normal``) against the sequential baseline's."""
    env, seq = envs.make(name), SequentialNavEnv(name)
    _compare_camera(env, seq, np.concatenate([_poses(env.spec, 3), _poses(env.spec, 3, seed=1)]))


def test_physics_matches_mjx_backend():
    env, seq = envs.make("env1", physics="mjx"), SequentialNavEnv("env1")
    step = jax.jit(env.physics.step)
    q, dq = jnp.array([-0.9, 0.1, 3.0], jnp.float32), jnp.zeros(3, jnp.float32)
    qs, dqs = np.asarray(q, np.float64), np.zeros(3)
    for a in (0, 0, 1, 2, 2, 0, 1, 1, 0, 2):
        v, w = robot.action_command(a, env.config.action_table)
        np.testing.assert_allclose(seq.commands[a], [float(v), float(w)], atol=1e-6)
        q, dq = step(q, dq, v, w)
        qs, dqs = seq.physics_step(qs, dqs, *seq.commands[a])
        np.testing.assert_allclose(qs, np.asarray(q), atol=1e-4)
        np.testing.assert_allclose(dqs, np.asarray(dq), atol=1e-4)


def test_step_matches_jax_env():
    env, seq = envs.make("env1", n_beams=90), SequentialNavEnv("env1", n_beams=90)
    state = env.reset(jax.random.PRNGKey(0))
    state = state.replace(qpos=jnp.array([-0.9, 0.2, 0.4], jnp.float32))
    seq.reset(0)
    seq.set_state(state.qpos, target=state.target)
    step = jax.jit(env.step)
    for a in (0, 0, 1, 0, 2, 2, 0, 1, 0, 0):
        state = step(state, jnp.int32(a))
        _, reward, terminated, truncated, info = seq.step(a)
        assert not (terminated or truncated or bool(state.terminated) or bool(state.truncated))
        np.testing.assert_allclose(seq.qpos, np.asarray(state.qpos), atol=1e-4)
        np.testing.assert_allclose(reward, float(state.reward), atol=1e-4)
        np.testing.assert_allclose(info["next_obs"]["lidar"], np.asarray(state.next_obs["lidar"]), atol=1e-4)
        assert info["episode_length"] == int(state.step_count)


def test_crash_and_reward_are_the_envs():
    """The baseline judges a transition with the env's own crash test and reward (no port to drift)."""
    for kind in ("distance", "orientation"):
        seq = SequentialNavEnv("env4", reward=kind, r_crashed=-30.0)
        env = envs.make("env4", reward=kind, r_crashed=-30.0)
        state = jax.jit(env.reset)(jax.random.PRNGKey(1))
        step = jax.jit(env.step)
        rng = np.random.default_rng(0)
        crashes = 0
        for pose in np.concatenate([rng.uniform(-1.7, 1.7, (40, 2)), rng.uniform(-np.pi, np.pi, (40, 1))], -1):
            s = state.replace(qpos=jnp.asarray(pose, jnp.float32), step_count=jnp.int32(1))
            new = step(s, jnp.int32(0))
            seq.reset(0)
            seq.set_state(np.asarray(s.qpos), target=np.asarray(s.target))
            _, reward, terminated, _, info = seq.step(0)
            assert info["crashed"] == bool(new.info["crashed"]) and terminated == bool(new.terminated)
            np.testing.assert_allclose(reward, float(new.reward), atol=1e-4)
            crashes += info["crashed"]
        assert 0 < crashes < 40


def test_sequential_learner_state_net_uses_lr_state():
    cfg = C.preset("tiny", batch_size=8, state_batch_size=8, state_update_steps=2,
                   env_overrides=(("n_beams", 16), ("camera_width", 8), ("camera_height", 6)))
    frozen = SequentialLearner(cfg, seed=0, hypers=C.hypers(lr_state=0.0))
    for _ in range(12):
        frozen.step(eps=1.0)
    before = jax.tree_util.tree_map(np.asarray, frozen.s_params)
    assert frozen.time_state_update() > 0
    for a, b in zip(jax.tree_util.tree_leaves(before), jax.tree_util.tree_leaves(frozen.s_params)):
        np.testing.assert_array_equal(a, np.asarray(b))  # lr_state=0: no step, whatever lr_q is
    moving = SequentialLearner(cfg, seed=0, hypers=C.hypers(lr_q=0.0))
    for _ in range(12):
        moving.step(eps=1.0)
    before = jax.tree_util.tree_map(np.asarray, moving.s_params)
    moving.time_state_update()
    assert any(not np.array_equal(a, np.asarray(b))
               for a, b in zip(jax.tree_util.tree_leaves(before), jax.tree_util.tree_leaves(moving.s_params)))


def test_auto_reset_and_truncation():
    seq = SequentialNavEnv("env1", n_beams=16, camera_width=8, camera_height=6)
    obs, info = seq.reset(3)
    assert obs["camera"].shape == (6, 8, 3) and obs["camera"].dtype == np.uint8
    assert obs["lidar"].shape == (16,) and obs["lidar"].dtype == np.float32
    seq.set_state([-1.3, 0.0, np.pi])  # facing the west wall, 0.1 m behind the footprint
    for _ in range(20):
        obs, reward, terminated, truncated, info = seq.step(0)
        if terminated:
            break
    assert terminated and info["crashed"] and reward == seq.config.r_crashed
    assert seq.step_count == 0 and not np.array_equal(info["pose"], info["next_pose"])
    seq = SequentialNavEnv("env1", n_beams=16, camera_width=8, camera_height=6, max_steps=3)
    seq.reset(0)
    seq.set_state([-0.9, 0.0, 0.0])
    out = [seq.step(1)[2:4] for _ in range(3)]
    assert out == [(False, False), (False, False), (False, True)]
    assert run_sequential(seq, lambda o: 0, 5) > 0
