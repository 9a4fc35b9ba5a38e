"""experiments/patch_layout_bench.py: every convolution form it times computes the camera's convolutions."""

import importlib.util
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("patch_layout_bench",
                                               os.path.join(ROOT, "experiments", "patch_layout_bench.py"))
B = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(B)


@pytest.fixture(autouse=True)
def _full_precision():
    with jax.default_matmul_precision("highest"):
        yield


@pytest.mark.parametrize("variant", ["offset_major", "two_stage", "gather", "centred_int16", "shifted_sum"])
def test_first_layer_forms_equal_the_convolution_of_normalised_pixels(variant):
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    pixels = jax.random.randint(k1, (2, 24, 32, 3), 0, 256).astype(jnp.uint8)
    pixels = pixels.at[0, 0, 0].set(jnp.array([0, 255, 128], jnp.uint8))  # the extremes, at a padded corner
    kernel = 0.1 * jax.random.normal(k2, (5, 5, 3, 16))
    x = pixels.astype(jnp.float32) / 255.0 - 0.5
    want = jax.lax.conv_general_dilated(x, kernel, (2, 2), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))
    np.testing.assert_allclose(B.first_layer(variant, kernel, pixels), want, atol=1e-5)


@pytest.mark.parametrize("layout", ["channel_major", "offset_major", "two_stage"])
def test_both_layers_of_each_layout_equal_the_convolutions(layout):
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    images = jax.random.uniform(keys[0], (2, 24, 32, 3))
    kernels = tuple(0.1 * jax.random.normal(k, (*w, c_in, c_out)) for k, (w, _, c_in, c_out) in zip(keys[1:], B.LAYERS))
    np.testing.assert_allclose(B.camera(layout, kernels, images), B.camera("lax", kernels, images), atol=1e-5)


@pytest.mark.parametrize("build", ["two_stage_patches", "gathered_patches"])
@pytest.mark.parametrize("window,strides,shape", [((5, 5), (2, 2), (2, 24, 32, 3)), ((3, 3), (2, 2), (2, 12, 16, 16))])
def test_other_patch_builds_are_the_offset_major_patches_bit_for_bit(build, window, strides, shape):
    x = jax.random.normal(jax.random.PRNGKey(2), shape)
    want = B.strided_patches(x, window, strides, "SAME", offsets_minor=False)
    got = getattr(B, build)(x, window, strides, "SAME")
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
