"""The State-Net's convolution implementations: the same parameters, outputs and gradients.

The comparisons run at full float32 matmul precision: on a GPU the default may be TF32, whose
rounding differs between a convolution and a matmul of the same numbers (about 1e-3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import networks
from rsprior_jax.networks import StateNet, gathered_patches, strided_patches


def _inputs(B=3, H=12, W=16, beams=40):
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    camera = jax.random.randint(k1, (B, H, W, 3), 0, 256).astype(jnp.uint8)
    lidar = jax.random.uniform(k2, (B, beams), minval=0.1, maxval=3.5)
    return camera, lidar


@pytest.fixture(autouse=True)
def _full_precision():
    with jax.default_matmul_precision("highest"):
        yield


@pytest.mark.parametrize("impl", ["patches", "slices"])
@pytest.mark.parametrize("modality", ["camera+lidar", "camera", "lidar"])
def test_patch_convolutions_equal_nn_conv(modality, impl):
    camera, lidar = _inputs()
    lax_net, patch_net = (StateNet(5, modality, 16, conv_impl=i) for i in ("lax", impl))
    params = lax_net.init(jax.random.PRNGKey(1), camera, lidar)
    # Same parameter tree (names, shapes, initial values) ...
    same_init = patch_net.init(jax.random.PRNGKey(1), camera, lidar)
    assert jax.tree_util.tree_structure(same_init) == jax.tree_util.tree_structure(params)
    for a, b in zip(jax.tree_util.tree_leaves(same_init), jax.tree_util.tree_leaves(params)):
        np.testing.assert_array_equal(a, b)
    # ... same states and gradients.
    np.testing.assert_allclose(patch_net.apply(params, camera, lidar), lax_net.apply(params, camera, lidar), atol=1e-5)
    loss = lambda net: (lambda p: jnp.sum(jnp.sin(net.apply(p, camera, lidar))))
    g_lax, g_patch = jax.grad(loss(lax_net))(params), jax.grad(loss(patch_net))(params)
    for a, b in zip(jax.tree_util.tree_leaves(g_patch), jax.tree_util.tree_leaves(g_lax)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("impl", ["patches", "slices"])
def test_patch_convolutions_under_vmap_over_runs(impl):
    camera, lidar = _inputs()
    lax_net, patch_net = (StateNet(4, "camera+lidar", 16, conv_impl=i) for i in ("lax", impl))
    params = jax.vmap(lambda k: lax_net.init(k, camera, lidar))(jax.random.split(jax.random.PRNGKey(2), 2))
    run = lambda net: jax.vmap(lambda p: net.apply(p, camera, lidar))(params)
    np.testing.assert_allclose(run(patch_net), run(lax_net), atol=1e-5)


@pytest.mark.parametrize(
    "shape, window, strides, padding",
    [
        ((2, 24, 32, 3), (5, 5), (2, 2), "SAME"),  # the camera's conv1
        ((2, 12, 16, 16), (3, 3), (2, 2), "SAME"),  # conv2
        ((2, 13, 11, 2), (5, 3), (2, 3), "SAME"),  # odd sizes: uneven SAME padding
        ((2, 9, 10, 3), (3, 4), (1, 2), "VALID"),
        ((2, 366, 1), (7,), (2,), "VALID"),  # the LiDAR conv after its wrap-pad
        ((2, 11, 11, 2), (2, 2), (4, 4), "SAME"),  # stride > window: gaps between patches, SAME pads nothing
    ],
)
def test_strided_patches_are_the_patch_convolutions(shape, window, strides, padding):
    """The same patches, value for value: both are exact copies of the inputs (or padding zeros)."""
    x = jax.random.normal(jax.random.PRNGKey(3), shape)
    spatial = "DHW"[-len(window) :]
    dims = (f"N{spatial}C", f"OI{spatial}", f"N{spatial}C")
    want = jax.lax.conv_general_dilated_patches(
        x, window, strides, padding, dimension_numbers=dims, precision=jax.lax.Precision.HIGHEST
    )
    np.testing.assert_array_equal(strided_patches(x, window, strides, padding), want)
    # offset-major: the same values, each patch's [C, prod(window)] block transposed
    other = np.asarray(strided_patches(x, window, strides, padding, offsets_minor=False))
    c, k = shape[-1], int(np.prod(window))
    swapped = np.swapaxes(np.asarray(want).reshape(*want.shape[:-1], c, k), -1, -2).reshape(want.shape)
    np.testing.assert_array_equal(other, swapped)
    # gathered: offset-major's patches, bit for bit
    np.testing.assert_array_equal(gathered_patches(x, window, strides, padding), other)


def test_slices_states_and_gradients_are_those_of_strided_patches_in_every_layer(monkeypatch):
    """`slices` gathers the camera's first-layer patches (the same values and layout as strided slices, so the same
    matmul): its states and gradients are those of strided slices in every layer, bit for bit."""
    camera, lidar = _inputs(H=24, W=32)
    net = StateNet(5, "camera+lidar", 16, conv_impl="slices")
    params = net.init(jax.random.PRNGKey(5), camera, lidar)
    loss = lambda p: jnp.sum(jnp.sin(net.apply(p, camera, lidar)))
    got = jax.jit(jax.value_and_grad(loss))(params)
    monkeypatch.setattr(networks, "gathered_patches", lambda *a: strided_patches(*a, offsets_minor=False))
    want = jax.jit(jax.value_and_grad(loss))(params)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        np.testing.assert_array_equal(a, b)


def test_slices_sum_the_patch_convolutions_products_in_another_order():
    """"slices" lays its patches out offset-major and multiplies them by the kernel in its own order: the products
    of "patches", summed in another order, so the states agree to float32 rounding (not necessarily bit for bit)."""
    camera, lidar = _inputs()
    patch_net, slice_net = (StateNet(5, "camera+lidar", 16, conv_impl=i) for i in ("patches", "slices"))
    params = patch_net.init(jax.random.PRNGKey(4), camera, lidar)
    got, want = slice_net.apply(params, camera, lidar), patch_net.apply(params, camera, lidar)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert jnp.all(jnp.isfinite(got))


def test_unknown_conv_impl_is_refused():
    camera, lidar = _inputs()
    with pytest.raises(ValueError, match="conv_impl"):
        StateNet(4, "camera", 16, conv_impl="fft").init(jax.random.PRNGKey(0), camera, lidar)
