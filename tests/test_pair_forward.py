"""``pair_forward="joint"``: a prior gradient step's B observations and B next observations through the State-Net
in one pass of 2B instead of two passes of B. The network is per sample, so the loss is the same value; the
gradient sums the halves in one reduction instead of two, so it agrees within float reassociation, and so does a
whole update."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from rsprior_jax import buffer
from rsprior_jax import config as C
from rsprior_jax.networks import Decoder, StateNet
from rsprior_jax.state_learning import make_state_learning

from replays import random_replay


@pytest.fixture(scope="module", params=["patches", "slices"])
def setup(request):
    cfg = C.preset("tiny", conv_impl=request.param)
    H, W, beams = 12, 16, 40
    net = StateNet(cfg.state_dim, cfg.modality, cfg.hidden, fusion=cfg.fusion, conv_impl=cfg.conv_impl)
    example = dict(
        obs={"camera": jnp.zeros((H, W, 3), jnp.uint8), "lidar": jnp.zeros(beams)},
        next_obs={"camera": jnp.zeros((H, W, 3), jnp.uint8), "lidar": jnp.zeros(beams)},
        action=jnp.zeros((), jnp.int32), reward=jnp.zeros(()), terminated=jnp.zeros((), bool),
        truncated=jnp.zeros((), bool), target=jnp.zeros(2),
    )
    replay = random_replay(buffer.init(example, cfg.num_envs, 64))
    params = net.init(jax.random.PRNGKey(0), example["obs"]["camera"][None], example["obs"]["lidar"][None])
    hypers = C.hypers(w_branch=0.5)  # the branch priors on too: the joint pass feeds them its halves
    learnings = {
        pf: make_state_learning(cfg.replace(pair_forward=pf), net, Decoder((H, W), beams), optax.adam(1e-3), False)
        for pf in C.PAIR_FORWARDS
    }
    return learnings, params, replay, hypers


def test_one_step_same_loss_and_gradient_within_reassociation(setup):
    learnings, params, replay, hypers = setup
    out = {}
    for pf, learning in learnings.items():
        batch = learning.sample_batch(replay, jax.random.PRNGKey(3))
        grad = jax.jit(jax.value_and_grad(learning.loss_and_fractions, has_aux=True))
        (value, (terms, fractions)), grads = grad(params, batch, hypers)
        out[pf] = value, terms, fractions, grads
    (va, ta, fa, ga), (vb, tb, fb, gb) = out["apart"], out["joint"]
    np.testing.assert_allclose(vb, va, rtol=1e-6)
    for k in ta:
        np.testing.assert_allclose(tb[k], ta[k], rtol=1e-6, atol=1e-7, err_msg=k)
    for k in fa:
        np.testing.assert_array_equal(fb[k], fa[k])  # the masks do not involve the State-Net
    flat_a = jax.tree_util.tree_leaves_with_path(ga)
    for (path, a), b in zip(flat_a, jax.tree_util.tree_leaves(gb)):
        scale = float(jnp.max(jnp.abs(a)))
        assert scale > 0 or float(jnp.max(jnp.abs(b))) == 0, jax.tree_util.keystr(path)
        # float32 sums of 2B terms reassociated: a few ulps of the largest entry, not of each entry (the fuse
        # bias's gradient is a cancelling sum near zero, the priors being translation invariant)
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-5 * max(scale, 1.0), err_msg=jax.tree_util.keystr(path))


def test_an_update_agrees_within_reassociation(setup):
    """E gradient steps: the loss terms of the last step agree within float tolerance (Adam's normalisation
    amplifies the gradients' last bits into the parameters, as between "map" and "vmap")."""
    learnings, params, replay, hypers = setup
    tx = optax.adam(1e-3)
    terms = {}
    for pf, learning in learnings.items():
        run = jax.jit(learning.update_steps)
        _, _, terms[pf], _ = run(params, tx.init(params), replay, jax.random.PRNGKey(5), hypers)
    for k in terms["apart"]:
        np.testing.assert_allclose(terms["joint"][k], terms["apart"][k], rtol=5e-3, atol=1e-5, err_msg=k)


def test_unknown_form_is_refused():
    with pytest.raises(ValueError, match="pair_forward"):
        C.preset("tiny", pair_forward="both")


def test_joint_pass_feeds_each_half_its_target():
    """Multi-target arenas: the State-Net also sees the target; the joint pass gives both halves the transition's."""
    cfg = C.preset("tiny", conv_impl="slices")
    H, W, beams = 12, 16, 40
    net = StateNet(cfg.state_dim, cfg.modality, cfg.hidden, fusion=cfg.fusion, conv_impl=cfg.conv_impl)
    obs = {"camera": jnp.zeros((H, W, 3), jnp.uint8), "lidar": jnp.zeros(beams)}
    example = dict(obs=obs, next_obs=obs, action=jnp.zeros((), jnp.int32), reward=jnp.zeros(()),
                   terminated=jnp.zeros((), bool), truncated=jnp.zeros((), bool), target=jnp.zeros(2))
    replay = random_replay(buffer.init(example, cfg.num_envs, 64), seed=1)
    params = net.init(jax.random.PRNGKey(0), obs["camera"][None], obs["lidar"][None], jnp.zeros((1, 2)))
    values = {}
    for pf in C.PAIR_FORWARDS:
        decoder = Decoder((H, W), beams)
        learning = make_state_learning(cfg.replace(pair_forward=pf), net, decoder, optax.adam(1e-3), True)
        batch = learning.sample_batch(replay, jax.random.PRNGKey(4))
        values[pf] = jax.jit(learning.loss)(params, batch, C.hypers())[0]
    np.testing.assert_allclose(values["joint"], values["apart"], rtol=1e-6)
