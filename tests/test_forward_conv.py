"""``forward_conv_impl``: the State-Net's passes outside its gradient steps (acting, the cached-state refresh,
evaluation) with the convolutions as patches @ kernel: the same parameters, states within float rounding of
``nn.Conv``'s."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax.train import init_args, make_train

from replays import random_replay


@pytest.mark.parametrize("impl", ["slices", "patches"])
def test_refresh_within_rounding_of_lax(impl):
    base = C.preset("tiny", buffer_capacity=40)
    ref = make_train(base)
    runs = ref.init(*init_args(base, C.hypers(), 0))
    s_params = jax.tree_util.tree_map(lambda x: x[0], runs.s_params)
    replay = random_replay(jax.tree_util.tree_map(lambda x: x[0], runs.replay))
    want = jax.jit(ref.refresh_features)(s_params, replay)
    got = jax.jit(make_train(base.replace(forward_conv_impl=impl)).refresh_features)(s_params, replay)
    for k in ("feat", "next_feat"):
        assert got[k].shape == want[k].shape
        np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-5, err_msg=k)
        assert float(jnp.max(jnp.abs(want[k]))) > 1e-3  # the states are not all zero (else this checked nothing)


def test_unknown_impl_is_refused():
    with pytest.raises(ValueError, match="forward_conv_impl"):
        C.preset("tiny", forward_conv_impl="fft")
