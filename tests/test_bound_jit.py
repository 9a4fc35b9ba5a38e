"""``BoundJit``: a jitted program with read-only arrays bound as arguments, and the training chunk built on it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax import probe
from rsprior_jax.bound_jit import BoundJit, Lazy
from rsprior_jax.train import init_args, make_train


def test_bound_call_lower_and_compile_agree_and_take_the_array_as_an_argument():
    table = jnp.arange(4096, dtype=jnp.float32).reshape(64, 64)
    f = BoundJit(jax.jit(lambda x, t: x @ t + t[0]), (table,))
    x = jnp.ones((3, 64), jnp.float32)
    want = np.asarray(x @ table + table[0])
    lowered = f.lower(x)
    assert "dense<" not in lowered.as_text() or "4096" not in lowered.as_text()  # no 16 KB constant in the program
    assert len(lowered.as_text()) < 4000
    np.testing.assert_array_equal(np.asarray(f(x)), want)
    np.testing.assert_array_equal(np.asarray(lowered.compile()(x)), want)
    np.testing.assert_array_equal(np.asarray(f.trace(x).lower().compile()(x)), want)
    closed = jax.jit(lambda x: x @ table + table[0]).lower(x).as_text()
    assert len(closed) > 4 * len(lowered.as_text())  # the closed-over table is embedded: what BoundJit avoids


def test_the_chunk_takes_the_probe_set_as_an_argument():
    """The tiny preset's chunk: its probe set (256 camera images, uint8) is one of the program's parameters, and no
    constant of the program is that large."""
    config, _ = O.build("tiny")
    trainer = make_train(config)
    (probe_set,) = trainer.chunk.consts.shapes
    assert probe_set["obs"]["camera"].shape[0] == config.probe_size
    runs = jax.eval_shape(trainer.init, *init_args(config, C.hypers(), 0))
    text = trainer.chunk.lower(runs).as_text()
    cam = probe_set["obs"]["camera"]
    arg = "tensor<" + "x".join(str(d) for d in cam.shape) + "xui8>"
    main = next(line for line in text.splitlines() if "func.func public @main" in line)
    assert arg in main
    biggest = max((len(line) for line in text.splitlines() if "stablehlo.constant dense<" in line), default=0)
    assert biggest < np.prod(cam.shape)  # the camera images would take two hex digits per byte


def test_lazy_consts_compile_from_their_shapes_and_are_made_once_and_checked():
    made = []

    def make():
        made.append(1)
        return (jnp.full((8,), 2.0, jnp.float32),)

    f = BoundJit(jax.jit(lambda x, c: x * c), Lazy((jax.ShapeDtypeStruct((8,), jnp.float32),), make))
    compiled = f.lower(jnp.ones(8)).compile()
    assert not made  # lowered and compiled from the shapes alone
    np.testing.assert_array_equal(np.asarray(compiled(jnp.ones(8))), np.full(8, 2.0))
    np.testing.assert_array_equal(np.asarray(f.ready()(jnp.ones(8))), np.full(8, 2.0))
    assert made == [1]
    wrong = BoundJit(jax.jit(lambda x, c: x * c), Lazy((jax.ShapeDtypeStruct((8,), jnp.float32),),
                                                       lambda: (jnp.zeros(4),)))
    with pytest.raises(ValueError, match="not as their shapes"):
        wrong(jnp.ones(8))


def test_probe_shapes_are_the_probe_sets_and_the_chunk_explores_only_when_ready():
    config, _ = O.build("tiny")
    trainer = make_train(config)
    assert trainer.chunk.consts._values is None  # nothing explored to build or lower the chunk
    runs = jax.eval_shape(trainer.init, *init_args(config, C.hypers(), 0))
    trainer.chunk.lower(runs)
    assert trainer.chunk.consts._values is None
    data = probe.probe_dataset(trainer.env, config.probe_size)
    shapes = probe.probe_shapes(trainer.env, config.probe_size)
    assert {k: (v.shape, np.dtype(v.dtype)) for k, v in data.items()} == {
        k: (s.shape, np.dtype(s.dtype)) for k, s in shapes.items()}
    (bound,) = trainer.chunk.ready().consts.values()
    np.testing.assert_array_equal(np.asarray(bound["obs"]["camera"]), data["camera"])
    np.testing.assert_array_equal(np.asarray(bound["truth"]), data["truth"])
