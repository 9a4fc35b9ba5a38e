"""Tests for rsprior_jax.priors: hand-worked values, a loop reference, grads, jit."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax.priors import (
    DEFAULT_WEIGHTS,
    l2_regularisation,
    prior_losses,
    total_loss,
)

TERMS = ("temporal_coherence", "proportionality", "causality", "repeatability")
E = math.exp


def _batch_1d(valid=(True, True, True), action=(0, 1, 0)):
    # s = [0, 1, 3], ds = [1, 2, 0]; r = [0, 0, 1], dr = [1, 1, 0].
    return dict(
        s=jnp.array([[0.0], [1.0], [3.0]]),
        s_next=jnp.array([[1.0], [3.0], [3.0]]),
        reward=jnp.array([0.0, 0.0, 1.0]),
        reward_next=jnp.array([1.0, 1.0, 1.0]),
        action=jnp.array(action, jnp.int32),
        valid=jnp.array(valid),
    )


def _batch_2d(action=(1, 1, 0)):
    # s = [(0,0), (1,1), (3,0)], ds = [(1,0), (0,1), (0,0)]; dr = [1, 1, 0].
    return dict(
        s=jnp.array([[0.0, 0.0], [1.0, 1.0], [3.0, 0.0]]),
        s_next=jnp.array([[1.0, 0.0], [1.0, 2.0], [3.0, 0.0]]),
        reward=jnp.array([0.0, 0.0, 1.0]),
        reward_next=jnp.array([1.0, 1.0, 1.0]),
        action=jnp.array(action, jnp.int32),
        valid=jnp.array([True, True, True]),
    )


def _check(out, expected):
    assert set(out) == set(TERMS)
    for key in TERMS:
        np.testing.assert_allclose(
            float(out[key]), expected[key], rtol=1e-6, atol=1e-7, err_msg=key
        )


# ---------------------------------------------------------------- hand values


def test_reward_kind_1d_by_hand():
    # |ds|^2 = [1, 4, 0] -> L1 = 5/3.
    # Same dr pairs: (0,1) only -> L2 = (2-1)^2 = 1, L4 = e^-(1-0)^2 * 1 = e^-1.
    # Different r pairs: (0,2), (1,2) with |s diff|^2 = 9, 4 -> (e^-9+e^-4)/2.
    out = prior_losses(**_batch_1d(), kind="reward")
    _check(out, dict(temporal_coherence=5 / 3, proportionality=1.0,
                     causality=(E(-9) + E(-4)) / 2, repeatability=E(-1)))


def test_reward_kind_1d_tolerances_change_pairs():
    # reward_change_tol=1.5 admits every pair: (0,1),(0,2),(1,2).
    # L2 = (1 + 1 + 4)/3 = 2; L4 = (e^-1*1 + e^-9*1 + e^-4*4)/3.
    # reward_diff_tol=2 excludes every pair (max |r diff| = 1) -> L3 = 0.
    out = prior_losses(**_batch_1d(), kind="reward",
                       reward_change_tol=1.5, reward_diff_tol=2.0)
    _check(out, dict(temporal_coherence=5 / 3, proportionality=2.0,
                     causality=0.0,
                     repeatability=(E(-1) + E(-9) + 4 * E(-4)) / 3))


def test_reward_kind_1d_invalid_row_excluded():
    # Row 1 invalid: L1 = (1 + 0)/2; with tol 1.5 only pair (0,2) remains:
    # L2 = (0-1)^2 = 1, L4 = e^-9 * 1. Causality ignores valid: unchanged.
    out = prior_losses(**_batch_1d(valid=(True, False, True)), kind="reward",
                       reward_change_tol=1.5)
    _check(out, dict(temporal_coherence=0.5, proportionality=1.0,
                     causality=(E(-9) + E(-4)) / 2, repeatability=E(-9)))


def test_reward_kind_2d_by_hand():
    # |ds|^2 = [1, 1, 0] -> L1 = 2/3.
    # Same dr pair (0,1): norms equal -> L2 = 0, but |ds1-ds0|^2 = 2 and
    # |s1-s0|^2 = 2 -> L4 = 2 e^-2.
    # Different r pairs (0,2), (1,2): |s diff|^2 = 9, 5 -> (e^-9+e^-5)/2.
    out = prior_losses(**_batch_2d(), kind="reward")
    _check(out, dict(temporal_coherence=2 / 3, proportionality=0.0,
                     causality=(E(-9) + E(-5)) / 2, repeatability=2 * E(-2)))


def test_action_kind_1d_by_hand():
    # action = [0, 1, 0]: same-action pair (0,2) only.
    # L2 = (0-1)^2 = 1; L4 = e^-9 * (0-1)^2; r0=0, r2=1 differ -> L3 = e^-9.
    out = prior_losses(**_batch_1d(), kind="action")
    _check(out, dict(temporal_coherence=5 / 3, proportionality=1.0,
                     causality=E(-9), repeatability=E(-9)))


def test_action_kind_1d_invalid_row_excluded():
    # Row 2 invalid drops pair (0,2) from L2/L4 (-> 0); L1 = (1+4)/2.
    # Causality needs no valid row, so it stays e^-9.
    out = prior_losses(**_batch_1d(valid=(True, True, False)), kind="action")
    _check(out, dict(temporal_coherence=2.5, proportionality=0.0,
                     causality=E(-9), repeatability=0.0))


def test_action_kind_1d_reward_tolerance_excludes_pair():
    # Pair (0,2) has |r diff| = 1, not above 1.5 -> L3 = 0; others unchanged.
    out = prior_losses(**_batch_1d(), kind="action", reward_diff_tol=1.5)
    _check(out, dict(temporal_coherence=5 / 3, proportionality=1.0,
                     causality=0.0, repeatability=E(-9)))


def test_action_kind_2d_by_hand():
    # action = [1, 1, 0]: pair (0,1) only, as in the reward case for L2/L4,
    # but r0 == r1 so the causality pair is excluded -> L3 = 0.
    out = prior_losses(**_batch_2d(), kind="action")
    _check(out, dict(temporal_coherence=2 / 3, proportionality=0.0,
                     causality=0.0, repeatability=2 * E(-2)))


# ---------------------------------------------------------------- empty sets


@pytest.mark.parametrize("kind", ["reward", "action"])
@pytest.mark.parametrize("batch_size", [1, 4])
def test_empty_qualifying_set_is_exactly_zero(kind, batch_size):
    rng = np.random.default_rng(0)
    s = jnp.asarray(rng.normal(size=(batch_size, 3)), jnp.float32)
    s_next = s + 1.0
    zeros = jnp.zeros(batch_size)
    out = prior_losses(s, s_next, zeros, zeros + 1.0,
                       jnp.zeros(batch_size, jnp.int32),
                       jnp.zeros(batch_size, bool), kind=kind)
    for key in TERMS:
        value = float(out[key])
        assert not math.isnan(value), key
        assert value == 0.0, key


# ---------------------------------------------------------------- reference


def _reference(s, s_next, r, r_next, a, valid, kind, change_tol, diff_tol):
    s, s_next = s.astype(np.float64), s_next.astype(np.float64)
    ds, dr = s_next - s, r_next - r
    tc = [np.sum(ds[i] ** 2) for i in range(len(s)) if valid[i]]
    prop, rep, caus = [], [], []
    for i in range(len(s)):
        for j in range(len(s)):
            if i == j:
                continue
            sim = np.exp(-np.sum((s[j] - s[i]) ** 2))
            if kind == "reward":
                dyn = valid[i] and valid[j] and abs(dr[j] - dr[i]) < change_tol
                cau = abs(r[j] - r[i]) > diff_tol
            else:
                dyn = valid[i] and valid[j] and a[i] == a[j]
                cau = a[i] == a[j] and abs(r[j] - r[i]) > diff_tol
            if dyn:
                gap = np.linalg.norm(ds[j]) - np.linalg.norm(ds[i])
                prop.append(gap ** 2)
                rep.append(sim * np.sum((ds[j] - ds[i]) ** 2))
            if cau:
                caus.append(sim)
    mean = lambda xs: float(np.mean(xs)) if xs else 0.0
    return dict(temporal_coherence=mean(tc), proportionality=mean(prop),
                causality=mean(caus), repeatability=mean(rep)), len(prop), len(caus)


@pytest.mark.parametrize("kind", ["reward", "action"])
@pytest.mark.parametrize("seed", range(5))
def test_matches_loop_reference(kind, seed):
    rng = np.random.default_rng(seed)
    b, n = 7, 3
    s = (0.5 * rng.normal(size=(b, n))).astype(np.float32)
    s_next = (s + 0.5 * rng.normal(size=(b, n))).astype(np.float32)
    s_next[0] = s[0]  # a zero-length step must agree too
    r = rng.integers(-1, 2, size=b).astype(np.float32)
    r_next = rng.integers(-1, 2, size=b).astype(np.float32)
    a = rng.integers(0, 3, size=b).astype(np.int32)
    valid = rng.random(b) < 0.8
    expected, n_dyn, n_caus = _reference(s, s_next, r, r_next, a, valid,
                                         kind, 0.05, 0.05)
    assert n_dyn > 0 and n_caus > 0, "batch should exercise the pair masks"
    out = prior_losses(jnp.asarray(s), jnp.asarray(s_next), jnp.asarray(r),
                       jnp.asarray(r_next), jnp.asarray(a), jnp.asarray(valid),
                       kind=kind)
    for key in TERMS:
        np.testing.assert_allclose(float(out[key]), expected[key],
                                   rtol=1e-5, atol=1e-5, err_msg=key)


# ---------------------------------------------------------------- gradients


@pytest.mark.parametrize("kind", ["reward", "action"])
def test_gradients_finite_with_zero_steps(kind):
    batch = _batch_1d(action=(0, 0, 0))
    # Rows 1 and 2 do not move: |ds| = 0 is where a naive norm's grad is NaN.
    batch["s_next"] = batch["s"].at[0].add(1.0)
    params = {"w": jnp.ones((2, 2)), "b": jnp.zeros(2)}

    def objective(s, s_next):
        losses = prior_losses(s, s_next, batch["reward"], batch["reward_next"],
                              batch["action"], batch["valid"], kind=kind,
                              reward_change_tol=1.5)
        return total_loss(losses, DEFAULT_WEIGHTS, params)[0]

    gs, gs_next = jax.grad(objective, argnums=(0, 1))(batch["s"], batch["s_next"])
    assert np.all(np.isfinite(gs)) and np.all(np.isfinite(gs_next))
    assert np.any(gs != 0.0) and np.any(gs_next != 0.0)

    # All steps zero and nothing qualifying still yields finite gradients.
    same = jnp.zeros((3, 2))
    g_empty = jax.grad(lambda x: total_loss(
        prior_losses(x, x, jnp.zeros(3), jnp.zeros(3), jnp.arange(3),
                     jnp.zeros(3, bool), kind=kind),
        DEFAULT_WEIGHTS, {})[0])(same)
    assert np.all(np.isfinite(g_empty))


# ---------------------------------------------------------------- jit / kind


@pytest.mark.parametrize("kind", ["reward", "action"])
def test_jit_with_static_kind_and_traced_tolerances(kind):
    jitted = jax.jit(prior_losses, static_argnames="kind")
    batch = _batch_1d()
    for change_tol, diff_tol in [(0.05, 0.05), (1.5, 2.0)]:
        eager = prior_losses(**batch, kind=kind, reward_change_tol=change_tol,
                             reward_diff_tol=diff_tol)
        compiled = jitted(**batch, kind=kind,
                          reward_change_tol=jnp.float32(change_tol),
                          reward_diff_tol=jnp.float32(diff_tol))
        for key in TERMS:
            np.testing.assert_allclose(float(compiled[key]), float(eager[key]),
                                       rtol=1e-6, err_msg=key)


def test_unknown_kind_raises():
    with pytest.raises(ValueError, match="bogus"):
        prior_losses(**_batch_1d(), kind="bogus")
    with pytest.raises(ValueError, match="bogus"):
        jax.jit(prior_losses, static_argnames="kind")(**_batch_1d(), kind="bogus")


# ---------------------------------------------------------------- total loss


def test_l2_regularisation_is_mean_square_of_all_leaves():
    params = {"dense": {"kernel": jnp.array([[1.0, 2.0]]), "bias": jnp.array([3.0])}}
    assert float(l2_regularisation(params)) == pytest.approx(14.0 / 3)


def test_total_loss_with_default_weights():
    losses = dict(temporal_coherence=jnp.float32(1.0),
                  proportionality=jnp.float32(2.0),
                  causality=jnp.float32(3.0),
                  repeatability=jnp.float32(4.0))
    params = {"kernel": jnp.array([[1.0, 2.0]]), "bias": jnp.array([3.0])}
    # 3*1 + 15*2 + 15*3 + 15*4 + 3*(1+4+9)/3 = 3 + 30 + 45 + 60 + 14 = 152.
    total, terms = total_loss(losses, DEFAULT_WEIGHTS, params)
    assert float(total) == pytest.approx(152.0)
    assert float(terms["total"]) == pytest.approx(152.0)
    assert float(terms["regularisation"]) == pytest.approx(14.0 / 3)
    assert set(terms) == set(TERMS) | {"regularisation", "total"}


def test_total_loss_rejects_wrong_weight_keys():
    weights = dict(DEFAULT_WEIGHTS)
    del weights["w_reg"]
    with pytest.raises(ValueError, match="w_reg"):
        total_loss({k: 0.0 for k in TERMS}, weights, {})
