"""The autoencoder representation: decoder shapes, reconstruction loss, and its State-Net updates."""

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import config as C
from rsprior_jax.networks import LIDAR_MAX_RANGE, Decoder, reconstruction_loss
from rsprior_jax.sim import sensors
from rsprior_jax.train import PRIOR_TERMS, make_train


def test_networks_lidar_range_matches_the_sensor():
    assert LIDAR_MAX_RANGE == sensors.LIDAR_MAX_RANGE


def test_decoder_shapes_ranges_and_modalities():
    state = jax.random.normal(jax.random.PRNGKey(0), (2, 5))
    for modality, keys in (("camera+lidar", {"camera", "lidar"}), ("camera", {"camera"}), ("lidar", {"lidar"})):
        dec = Decoder((23, 30), 40, modality)  # not multiples of 4: cropped
        out = dec.apply(dec.init(jax.random.PRNGKey(1), state), state)
        assert set(out) == keys
        if "camera" in out:
            assert out["camera"].shape == (2, 23, 30, 3)
        if "lidar" in out:
            assert out["lidar"].shape == (2, 40)
        assert all(float(v.min()) >= 0 and float(v.max()) <= 1 for v in out.values())


def test_reconstruction_loss_is_per_sensor_mse():
    camera = jnp.full((2, 4, 4, 3), 255, jnp.uint8)
    lidar = jnp.full((2, 8), LIDAR_MAX_RANGE / 2)
    perfect = {"camera": jnp.ones((2, 4, 4, 3)), "lidar": jnp.full((2, 8), 0.5)}
    assert float(reconstruction_loss(perfect, camera, lidar)) == 0.0
    off = {"camera": jnp.full((2, 4, 4, 3), 0.5), "lidar": jnp.full((2, 8), 0.3)}
    np.testing.assert_allclose(float(reconstruction_loss(off, camera, lidar)), 0.25 + 0.04, rtol=1e-6)
    np.testing.assert_allclose(float(reconstruction_loss({"lidar": off["lidar"]}, camera, lidar)), 0.04, rtol=1e-6)


def test_autoencoder_trains_and_reconstruction_improves():
    cfg = C.preset("tiny", episodes=6, random_episodes=2, state_update_every=2, chunk_steps=20,
                   representation="autoencoder")
    trainer = make_train(cfg)
    hyp = {k: jnp.broadcast_to(v, (2,)) for k, v in C.hypers().items()}
    runs = trainer.init(jax.random.split(jax.random.PRNGKey(0), 2), hyp)
    assert set(runs.s_params) == {"params", "decoder"}
    init_params, init_opt = jax.tree_util.tree_map(jnp.copy, (runs.s_params, runs.s_opt))  # chunk donates runs
    for _ in range(3):
        runs, m = trainer.chunk(runs)
    assert int(np.asarray(runs.state_updates).min()) >= 1
    terms = jax.tree_util.tree_map(np.asarray, m["prior_terms"])
    assert set(terms) == set(PRIOR_TERMS)
    assert np.all(np.isfinite(terms["total"])) and np.all(terms["total"] > 0)
    assert all(np.all(terms[k] == 0) for k in PRIOR_TERMS if k != "total")
    assert np.all(np.isfinite(np.asarray(m["td_loss_sum"])))
    assert int(np.asarray(runs.q_updates).min()) > 0
    for name in ("params", "decoder"):  # the one optimiser moved encoder and decoder
        moved = jax.tree_util.tree_leaves(runs.s_params[name])[0]
        assert not np.allclose(moved, jax.tree_util.tree_leaves(init_params[name])[0])

    # From the initial params, State-Net updates on replay lower the loss on a fixed replay batch.
    first = lambda tree: jax.tree_util.tree_map(lambda x: x[0], tree)
    replay, h = first(runs.replay), first(hyp)
    batch = trainer.sample_state_batch(replay, jax.random.PRNGKey(5))
    loss = jax.jit(lambda p: trainer.state_loss(p, batch, h)[0])
    update = jax.jit(trainer.state_update)
    params, opt = first(init_params), first(init_opt)
    before = float(loss(params))
    for i in range(5):
        params, opt, _ = update(params, opt, replay, jax.random.PRNGKey(10 + i), h)
    after = float(loss(params))
    assert np.isfinite(after) and after < 0.7 * before, (before, after)
