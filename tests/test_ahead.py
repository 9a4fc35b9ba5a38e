"""drivers/ahead.py: programs compiled in threads give jit's results, and a compile's error reaches the caller."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax.drivers.ahead import Compiling


def test_compiled_in_a_thread_equals_jit():
    fn = jax.jit(lambda x, y: (jnp.sin(x) @ y, jnp.cumsum(y)), donate_argnums=1)
    x, y = jnp.arange(12.0).reshape(3, 4), jnp.linspace(0.0, 1.0, 16).reshape(4, 4)
    job = Compiling("f", fn, jax.ShapeDtypeStruct(x.shape, x.dtype), jax.ShapeDtypeStruct(y.shape, y.dtype))
    got = job.get()(x, jnp.array(y))
    want = fn(x, jnp.array(y))
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    assert job.get() is job.get()  # compiled once


def test_a_compile_error_is_raised_by_get():
    fn = jax.jit(lambda x: x @ x)  # [3] @ [3] is fine, [2, 3] @ [2, 3] is not
    job = Compiling("bad", fn, jax.ShapeDtypeStruct((2, 3), jnp.float32))
    with pytest.raises(TypeError):
        job.get()
