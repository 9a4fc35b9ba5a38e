"""Tests for rsprior_jax.buffer: every stored item carries its own (env, time) stamp."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import buffer

NUM_ENVS = 3
CAPACITY = 8
CAM = (4, 4, 3)

EXAMPLE = {
    "stamp": jax.ShapeDtypeStruct((2,), jnp.int32),  # (env, global time step)
    "cam": jax.ShapeDtypeStruct(CAM, jnp.uint8),
}

_insert = jax.jit(buffer.insert)
_sample = jax.jit(buffer.sample, static_argnames="batch_size")
_sample_pairs = jax.jit(buffer.sample_consecutive, static_argnames="batch_size")


def _cam_value(env, t):
    # Spans the full uint8 range so a silent widening/narrowing would show.
    return (env * 97 + t * 31 + 200) % 256


def _batch(t):
    env = np.arange(NUM_ENVS)
    stamp = np.stack([env, np.full(NUM_ENVS, t)], axis=-1).astype(np.int32)
    cam = np.broadcast_to(_cam_value(env, t)[:, None, None, None], (NUM_ENVS, *CAM))
    return {"stamp": jnp.asarray(stamp), "cam": jnp.asarray(cam.astype(np.uint8))}


def _filled(steps):
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    for t in range(steps):
        state = _insert(state, _batch(t))
    return state


def _written(steps):
    """Set of (env, t) that a buffer holds after `steps` inserts."""
    lo = max(0, steps - CAPACITY)
    return {(e, t) for e in range(NUM_ENVS) for t in range(lo, steps)}


def _pairs(items):
    return {tuple(map(int, s)) for s in np.asarray(items["stamp"])}


def test_init_shapes_and_zeros():
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    assert state.data["stamp"].shape == (NUM_ENVS, CAPACITY, 2)
    assert state.data["cam"].shape == (NUM_ENVS, CAPACITY, *CAM)
    assert int(state.head) == 0 and int(state.count) == 0
    assert state.head.dtype == jnp.int32 and state.count.dtype == jnp.int32
    assert not np.any(np.asarray(state.data["cam"]))


@pytest.mark.parametrize("steps", [1, 5, CAPACITY, CAPACITY + 5, 3 * CAPACITY + 3])
def test_sample_only_written_and_all_reachable(steps):
    state = _filled(steps)
    assert int(state.count) == min(steps, CAPACITY)
    assert int(state.head) == steps % CAPACITY
    assert int(buffer.num_transitions(state)) == min(steps, CAPACITY) * NUM_ENVS

    items = _sample(state, jax.random.key(steps), batch_size=4000)
    seen = _pairs(items)
    assert seen <= _written(steps), f"sampled unwritten/overwritten items {seen - _written(steps)}"
    assert seen == _written(steps), "some written items were never sampled"

    # Payload travels with its stamp: cam of each item matches its (env, t).
    stamp = np.asarray(items["stamp"])
    cam = np.asarray(items["cam"])
    expected = _cam_value(stamp[:, 0], stamp[:, 1]).astype(np.uint8)
    np.testing.assert_array_equal(cam, np.broadcast_to(expected[:, None, None, None], cam.shape))


def test_sample_empty_buffer_does_not_crash():
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    items = _sample(state, jax.random.key(0), batch_size=16)
    assert items["stamp"].shape == (16, 2)


def test_uint8_preserved():
    state = _filled(CAPACITY + 2)
    assert state.data["cam"].dtype == jnp.uint8
    items = _sample(state, jax.random.key(1), batch_size=64)
    first, second = _sample_pairs(state, jax.random.key(2), batch_size=64)
    assert items["cam"].dtype == jnp.uint8
    assert first["cam"].dtype == jnp.uint8 and second["cam"].dtype == jnp.uint8
    # Values above 127 survive, i.e. nothing went through int8 or got rescaled.
    assert int(np.asarray(state.data["cam"]).max()) > 200


def test_insert_rejects_lossy_dtype():
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    bad = dict(_batch(0), cam=jnp.full((NUM_ENVS, *CAM), 0.5, jnp.float32))
    with pytest.raises(TypeError):
        buffer.insert(state, bad)


def test_insert_rejects_wrong_env_count():
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    bad = jax.tree.map(lambda x: x[:-1], _batch(0))
    with pytest.raises(ValueError):
        buffer.insert(state, bad)


@pytest.mark.parametrize("steps", [2, 3, CAPACITY, CAPACITY + 1, CAPACITY + 5, 4 * CAPACITY - 1])
def test_sample_consecutive_adjacent_same_env_never_crossing_head(steps):
    state = _filled(steps)
    first, second = _sample_pairs(state, jax.random.key(100 + steps), batch_size=4000)
    s1, s2 = np.asarray(first["stamp"]), np.asarray(second["stamp"])

    np.testing.assert_array_equal(s1[:, 0], s2[:, 0])  # same env
    np.testing.assert_array_equal(s2[:, 1] - s1[:, 1], 1)  # exactly one step later
    written = _written(steps)
    assert _pairs(first) <= written and _pairs(second) <= written
    # Newest step never starts a pair, so the head is never crossed.
    assert s1[:, 1].max() < steps - 1

    # Every valid pair start is reachable.
    lo = max(0, steps - CAPACITY)
    expected_starts = {(e, t) for e in range(NUM_ENVS) for t in range(lo, steps - 1)}
    assert _pairs(first) == expected_starts


def test_insert_and_sample_trace_once():
    traces = {"insert": 0, "sample": 0}

    def counted_insert(state, batch):
        traces["insert"] += 1
        return buffer.insert(state, batch)

    def counted_sample(state, key):
        traces["sample"] += 1
        return buffer.sample_consecutive(state, key, batch_size=8)

    ins = jax.jit(counted_insert)
    smp = jax.jit(counted_sample)
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    for t in range(3 * CAPACITY):  # runs through several wraparounds
        state = ins(state, _batch(t))
        if t >= 1:
            smp(state, jax.random.key(t))
    assert traces == {"insert": 1, "sample": 1}


def test_insert_inside_scan():
    # The trainer inserts from within lax.scan; head/count must advance as traced values.
    state = buffer.init(EXAMPLE, NUM_ENVS, CAPACITY)
    steps = CAPACITY + 3
    batches = jax.tree.map(lambda *xs: jnp.stack(xs), *[_batch(t) for t in range(steps)])

    def body(s, b):
        return buffer.insert(s, b), None

    state, _ = jax.lax.scan(body, state, batches)
    ref = _filled(steps)
    assert int(state.head) == int(ref.head) and int(state.count) == int(ref.count)
    jax.tree.map(np.testing.assert_array_equal, state.data, ref.data)


@pytest.mark.parametrize("capacity", [1, 0, -3])
def test_capacity_below_two_raises(capacity):
    with pytest.raises(ValueError, match=f"capacity must be >= 2, got {capacity}"):
        buffer.init(EXAMPLE, NUM_ENVS, capacity)


def test_num_envs_below_one_raises():
    with pytest.raises(ValueError, match="num_envs must be >= 1, got 0"):
        buffer.init(EXAMPLE, 0, CAPACITY)


def test_init_from_concrete_arrays():
    example = {"obs": jnp.ones((5,), jnp.float32), "done": np.bool_(False)}
    state = buffer.init(example, 2, 4)
    assert state.data["obs"].shape == (2, 4, 5) and state.data["obs"].dtype == jnp.float32
    assert state.data["done"].shape == (2, 4) and state.data["done"].dtype == jnp.bool_
