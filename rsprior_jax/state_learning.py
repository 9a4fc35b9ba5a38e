"""The State-Net's own learning: its training minibatch, its loss, and one update's E gradient steps.

``make_state_learning(...)`` -> ``StateLearning``, pure functions of one run's State-Net variables,
replay and hyperparameters (the trainer vmaps or maps them over runs):

* ``representation="priors"``: pairs of consecutive replay transitions, the reward-shaped (or the
  original action-matched) prior losses on the State-Net's states of their observations
  (``priors``), with the method's options: tolerances relative to the batch
  (``priors.pair_thresholds``), the authors' regularisation scale ``w_reg_sum`` and the priors on
  each branch's own prediction ``w_branch``;
* ``representation="autoencoder"``: uniform transitions and the reconstruction loss of State-Net +
  decoder (the decoder's params live in the State-Net variables as collection ``"decoder"``).

The loss also returns the fraction of the eligible pairs in each mask, which the trainer logs as
diagnostics of the update (NaN for the autoencoder, which has no pair masks).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import optax

from rsprior_jax import buffer, priors
from rsprior_jax.config import TrainConfig
from rsprior_jax.networks import Decoder, StateNet, reconstruction_loss
from rsprior_jax.sim.sensors import LIDAR_MAX_RANGE

PRIOR_TERMS = ("temporal_coherence", "proportionality", "causality", "repeatability", "regularisation", "total")
# The loss's optional parts, each behind a ``lax.cond``: the sorts of the batch-relative tolerances and the priors
# on each branch's own prediction. ``gates(hypers)`` says whether any of the runs of `hypers` needs each.
GATES = ("dynamics_sort", "causality_sort", "branch_priors")


@dataclasses.dataclass(frozen=True)
class StateLearning:
    sample_batch: Callable  # (replay, key) -> a State-Net training minibatch
    loss_and_fractions: Callable  # (params, batch, hypers[, reg_sum_grad, gates]) -> (loss, (terms, fractions))
    loss: Callable  # (params, batch, hypers) -> (loss, PRIOR_TERMS terms)
    update_steps: Callable  # (params, opt, replay, key, hypers[, gates]) -> (params, opt, last terms, mean fractions)
    gates: Callable  # (hypers of one run or of several [R]) -> GATES scalar bools


def make_state_learning(
    config: TrainConfig, state_net: StateNet, decoder: Decoder, tx: optax.GradientTransformation, multi: bool
) -> StateLearning:
    """The State-Net learning of ``config.representation`` ("priors" or "autoencoder"); `state_net` computes
    the update's convolutions as ``config.conv_impl`` says, `tx` is the State-Net's optimiser, `multi`: the
    arena has several targets (the State-Net then also sees the target)."""
    rep = config.representation

    def sample_batch(replay, key):
        """Priors: consecutive replay pairs (first, second); autoencoder: uniform transitions."""
        if rep == "autoencoder":
            return buffer.sample(replay, key, config.state_batch_size)
        return buffer.sample_consecutive(replay, key, config.state_batch_size)

    def gates(hypers):
        """{GATES: scalar bool}: whether the optional parts are computed. `hypers`: one run's, or several runs'
        (leading axis [R]), then whether any run needs each part. Under a vmap over runs the gates must be
        computed outside it and passed unbatched: a ``lax.cond`` on a batched predicate computes both branches,
        so every run would pay for two B^2 sorts and the branch priors (and their gradients) in every step."""
        dyn, caus = priors.sort_gates(hypers["dynamics_pair_frac"], hypers["causality_pair_frac"])
        return dict(zip(GATES, (dyn, caus, jnp.any(jnp.asarray(hypers["w_branch"]) > 0))))

    def loss_and_fractions(p, batch, hypers, reg_sum_grad=True, gate=None):
        """The loss -> (loss, (PRIOR_TERMS terms, mask fractions {dynamics_pair_frac, causality_pair_frac})).

        ``reg_sum_grad=False``: the w_reg_sum term is in the value but not in the gradient (the caller adds its
        gradient with ``priors.add_kernel_sq_sum_grad``). `gate`: ``gates``' dict (default: this run's own); a part
        gated on is computed and then used only where this run's hyperparameter asks for it.
        """
        if rep == "autoencoder":
            obs = batch["obs"]
            s = state_net.apply(p, obs["camera"], obs["lidar"], batch["target"] if multi else None)
            recon = decoder.apply({"params": p["decoder"]}, s)
            loss = reconstruction_loss(recon, obs["camera"], obs["lidar"], LIDAR_MAX_RANGE)
            nan = jnp.full((), jnp.nan, jnp.float32)  # no pair masks
            return loss, (
                {k: loss if k == "total" else jnp.zeros_like(loss) for k in PRIOR_TERMS},
                {"dynamics_pair_frac": nan, "causality_pair_frac": nan},
            )
        gate = gates(hypers) if gate is None else gate
        first, second = batch
        valid = ~(first["terminated"] | first["truncated"])
        tgt = first["target"] if multi else None
        if config.pair_forward == "joint":  # one pass of 2B: [obs; next_obs]
            both = lambda k: jnp.concatenate([first["obs"][k], first["next_obs"][k]])
            s2, branches2 = state_net.apply(
                p, both("camera"), both("lidar"), None if tgt is None else jnp.concatenate([tgt, tgt]),
                return_branches=True,
            )
            (s, s_next), halves = jnp.split(s2, 2), {k: jnp.split(v, 2) for k, v in branches2.items()}
            branches, branches_next = ({k: v[i] for k, v in halves.items()} for i in (0, 1))
        else:
            s, branches = state_net.apply(p, first["obs"]["camera"], first["obs"]["lidar"], tgt, return_branches=True)
            s_next, branches_next = state_net.apply(
                p, first["next_obs"]["camera"], first["next_obs"]["lidar"], tgt, return_branches=True
            )
        tols = priors.pair_thresholds(
            first["reward"],
            second["reward"],
            valid,
            hypers["dynamics_pair_frac"],
            hypers["causality_pair_frac"],
            hypers["reward_change_tol"],
            hypers["reward_diff_tol"],
            sort=(gate["dynamics_sort"], gate["causality_sort"]),
        )
        pairs = (first["reward"], second["reward"], first["action"], valid, config.prior_kind, *tols)
        weights = {k: hypers[k] for k in priors.DEFAULT_WEIGHTS}
        loss, terms = priors.total_loss(priors.prior_losses(s, s_next, *pairs), weights, p)

        # The authors' regularisation scale, and the same priors on each branch's own prediction (both 0 by
        # default). Where a weight is 0 the updates must be those of the plain method bit for bit. Measured:
        # w_reg_sum * sum(k^2) in the differentiated loss, with w_reg_sum = 0, changed the updates in the last
        # bits (presumably XLA combining its gradient with w_reg's, 2 c k + 0 k), so the State-Net update adds the
        # w_reg_sum gradient itself (priors.add_kernel_sq_sum_grad); the branch priors sit behind a cond.
        # Checkpointed: differentiated behind a cond, its residuals (the pairwise differences, B^2 per prior and
        # branch) would be outputs of both branches, and the untaken one writes them as zeros in every gradient
        # step; rematerialised, the residuals are its inputs only, and the taken branch recomputes the rest.
        @jax.checkpoint
        def branch_priors():
            no_reg = {**weights, "w_reg": jnp.zeros_like(weights["w_reg"])}
            return sum(
                priors.total_loss(priors.prior_losses(branches[k], branches_next[k], *pairs), no_reg, {})[0]
                for k in branches
            )

        zero = jnp.zeros((), jnp.float32)
        reg_sum = hypers["w_reg_sum"] * priors.kernel_sq_sum(p)
        loss = loss + (reg_sum if reg_sum_grad else jax.lax.stop_gradient(reg_sum))
        w_branch = hypers["w_branch"]
        loss = loss + jax.lax.cond(
            gate["branch_priors"], lambda: jnp.where(w_branch > 0, w_branch * branch_priors(), zero), lambda: zero
        )
        terms["total"] = loss
        return loss, (terms, priors.mask_fractions(*pairs))

    def loss(p, batch, hypers):
        """The State-Net's training loss on a ``sample_batch`` batch -> (loss, PRIOR_TERMS terms)."""
        value, (terms, _) = loss_and_fractions(p, batch, hypers)
        return value, terms

    def update_steps(params, opt, replay, key, hypers, gate=None):
        """E gradient steps of the loss, each on a fresh replay minibatch
        -> (params, opt, last step's terms, mask fractions averaged over the steps). `gate`: as in
        ``loss_and_fractions``; a vmap over runs passes the runs' ``gates`` unbatched (``vmap_over_runs``)."""

        def one(carry, k):
            p, o, _ = carry
            batch = sample_batch(replay, k)
            (_, (terms, fractions)), grads = jax.value_and_grad(loss_and_fractions, has_aux=True)(
                p, batch, hypers, rep != "priors", gate
            )
            if rep == "priors":
                grads = priors.add_kernel_sq_sum_grad(grads, p, hypers["w_reg_sum"])
            updates, o = tx.update(grads, o, p)
            # the last step's terms ride in the carry (only they are returned), not stacked over the steps: two
            # arrays written per step (the fractions, for their mean), not eight
            return (optax.apply_updates(p, updates), o, terms), fractions

        no_terms = {k: jnp.zeros((), jnp.float32) for k in PRIOR_TERMS}
        (params, opt, terms), fractions = jax.lax.scan(
            one, (params, opt, no_terms), jax.random.split(key, config.state_update_steps)
        )
        return params, opt, terms, jax.tree_util.tree_map(lambda f: jnp.mean(f, 0), fractions)

    return StateLearning(sample_batch, loss_and_fractions, loss, update_steps, gates)


def vmap_over_runs(fn: Callable, gates: Callable) -> Callable:
    """`fn(s_params, s_opt, replay, key, hypers, gate)` of one run -> the same of R runs (leading axis [R] on
    every argument), vmapped, with the gate of all R runs' hypers (``StateLearning.gates``) passed unbatched."""
    return lambda *args: jax.vmap(fn, in_axes=(0, 0, 0, 0, 0, None))(*args, gates(args[4]))
