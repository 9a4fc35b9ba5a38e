"""The runs' keys made on the host (``keys.host_keys``) and the hyperparameters as host scalars: the same values as the
device's programs gave, as host arrays."""

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import config as C
from rsprior_jax.drivers import sweep
from rsprior_jax.keys import host_keys
from rsprior_jax.train import init_args


def test_host_keys_are_the_default_devices_keys_as_host_arrays():
    for seed in (0, 1, 7, 2**31 - 1):
        split = host_keys(lambda: jax.random.split(jax.random.PRNGKey(seed), 5))
        assert isinstance(split, np.ndarray) and split.dtype == np.uint32 and split.shape == (5, 2)
        np.testing.assert_array_equal(split, np.asarray(jax.random.split(jax.random.PRNGKey(seed), 5)))
        folded = host_keys(lambda: [jax.random.fold_in(jax.random.PRNGKey(seed), i) for i in range(4)])
        np.testing.assert_array_equal(
            folded, np.stack([np.asarray(jax.random.fold_in(jax.random.PRNGKey(seed), i)) for i in range(4)]))


def test_hypers_are_host_float32_scalars_with_the_casts_values():
    given = {"eps": 0.1, "w_causality": 5.3}
    h = C.hypers(**given)
    assert all(isinstance(v, np.float32) for v in h.values())
    for k, v in {**C.DEFAULT_HYPERS, **given}.items():
        assert np.asarray(h[k]).tobytes() == np.asarray(jnp.float32(v)).tobytes(), k


def test_init_args_are_host_arrays_with_the_device_formulas_values():
    config = C.preset("tiny", num_seeds=3)
    keys, hyp = init_args(config, C.hypers(gamma=0.9), seed=4)
    assert isinstance(keys, np.ndarray)
    np.testing.assert_array_equal(keys, np.asarray(jax.random.split(jax.random.PRNGKey(4), 3)))
    for k, v in C.hypers(gamma=0.9).items():
        assert isinstance(hyp[k], np.ndarray) and hyp[k].dtype == np.float32 and hyp[k].shape == (3,)
        np.testing.assert_array_equal(hyp[k], np.asarray(jnp.broadcast_to(jnp.float32(v), (3,))))
    # a per-run list of values, as a test of mixed options passes it
    _, mixed = init_args(config, {**C.hypers(), "w_branch": [0.0, 0.5, 1.0]}, seed=4)
    np.testing.assert_array_equal(mixed["w_branch"], np.float32([0.0, 0.5, 1.0]))


def test_sweep_keys_depend_on_the_seed_only_and_match_fold_in():
    base = {k: float(v) for k, v in C.hypers().items()}
    s = sweep.Sweep(C.preset("tiny"), base, {"w_reg": [1.0, 3.0]}, 3, base_seed=11)
    members = [5, 0, 4, 3, 1]
    keys, _ = s.init_args(members)
    want = np.stack([np.asarray(jax.random.fold_in(jax.random.PRNGKey(11), r % 3)) for r in members])
    np.testing.assert_array_equal(keys, want)
