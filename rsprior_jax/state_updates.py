"""When and how the due runs' State-Net updates run inside the training chunk.

``make_state_updates(...)`` -> ``StateUpdates``, functions of all runs [R] at the end of a lockstep
step (``train``'s docstring says what each ``state_update_mode`` computes):

* ``maybe_state_update`` ("map" / "vmap"): every due run updates at the end of the step on which it
  fell due, behind a scalar test (any run due?; ``run_if``);
* ``coalesced_state_update`` ("coalesce"): the waiting runs update together when
  ``schedule.coalesce_release`` says so.

One run's update is ``StateLearning.update_steps`` (its E gradient steps), then
``UpdateDiagnostics.after_update`` (diagnostics, alignment) and, with cached states, the replay's
states recomputed (``refresh_features``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from rsprior_jax import priors
from rsprior_jax.config import TrainConfig
from rsprior_jax.schedule import coalesce_release, may_update, steps_to_due
from rsprior_jax.state_learning import StateLearning, vmap_over_runs


@dataclasses.dataclass(frozen=True)
class StateUpdates:
    maybe_state_update: Callable  # (runs, probe) -> runs; probe: UpdateDiagnostics.probe_arrays()
    coalesced_state_update: Callable  # (runs, held [R] bool, probe) -> runs


def make_state_updates(
    config: TrainConfig, learning: StateLearning, after_update: Callable, refresh_features: Callable, cached: bool
) -> StateUpdates:
    """`after_update`: ``UpdateDiagnostics.after_update``; `refresh_features(s_params, replay)`: one run's cached
    states; `cached`: the replay holds cached states ``feat`` / ``next_feat``."""

    def due_runs(runs):
        """[R] bool: the run has completed its next K episodes (and may still update)."""
        cap = runs.hypers["max_state_updates"]
        return (runs.episodes >= runs.next_state_update) & may_update(
            runs.next_state_update, runs.state_updates, cap, config.episodes
        )

    def state_update_of(runs, due, probe, vmapped: bool, group: int = 0):
        """The State-Net update of the `due` runs [R] bool: per due run in turn (``lax.map`` of a ``lax.cond``), or
        with its E gradient steps computed for every run at once by one vmapped program (kept by the due
        ones; with `group` > 0 for the due runs only, `group` at a time: ``grouped_steps``) and the rest
        (diagnostics, alignment, cached-state refresh: large batches through the State-Net, which under vmap
        would be grouped convolutions) per due run in turn. `probe`: the probe set (``UpdateDiagnostics``)."""

        def steps(s_params, s_opt, replay, key, hypers, gate=None):
            k_use, k_next = jax.random.split(key)
            return (*learning.update_steps(s_params, s_opt, replay, k_use, hypers, gate), k_next)

        def finish(s_params, new_params, fractions, q_params, q_target, replay, hypers):
            new_params, diag = after_update(s_params, new_params, fractions, q_params, q_target, replay, hypers, probe)
            feats = refresh_features(new_params, replay) if cached else {}
            return new_params, feats, diag

        def updated(s_params, s_opt, replay, key, hypers, q_params, q_target):
            new_params, s_opt, terms, fractions, k_next = steps(s_params, s_opt, replay, key, hypers)
            new_params, feats, diag = finish(s_params, new_params, fractions, q_params, q_target, replay, hypers)
            return new_params, s_opt, terms, k_next, feats, diag

        def cached_states(replay):
            return {k: replay.data[k] for k in ("feat", "next_feat")} if cached else {}

        def unchanged(s_params, s_opt, replay, key, prior_terms, diagnostics):
            return s_params, s_opt, prior_terms, key, cached_states(replay), diagnostics

        def per_run(args):
            s_params, s_opt, replay, key, hypers, prior_terms, diagnostics, q_params, q_target, is_due = args
            return jax.lax.cond(
                is_due,
                lambda: updated(s_params, s_opt, replay, key, hypers, q_params, q_target),
                lambda: unchanged(s_params, s_opt, replay, key, prior_terms, diagnostics),
            )

        def finish_per_run(args):
            s_params, new_params, fractions, q_params, q_target, replay, hypers, diagnostics, is_due = args
            return jax.lax.cond(
                is_due,
                lambda: finish(s_params, new_params, fractions, q_params, q_target, replay, hypers),
                lambda: (s_params, cached_states(replay), diagnostics),
            )

        if vmapped:
            if group:  # the due runs' gradient steps only, `group` runs per vmapped program
                new_params, s_opt, terms, fractions, keys = grouped_steps(
                    steps, runs, due, group, learning.gates, wide=config.coalesce_wide_group
                )
            else:  # the gradient steps: one wide program instead of R narrow ones, its loss's parts gated on where
                # any run needs them (unbatched gates: see ``StateLearning.gates``)
                new_params, s_opt, terms, fractions, keys = vmap_over_runs(steps, learning.gates)(
                    runs.s_params, runs.s_opt, runs.replay, runs.key, runs.hypers
                )
                keep = lambda new, old: jax.tree_util.tree_map(
                    lambda a, b: jnp.where(due.reshape(-1, *[1] * (a.ndim - 1)), a, b), new, old
                )
                s_opt, terms, keys = keep(s_opt, runs.s_opt), keep(terms, runs.prior_terms), keep(keys, runs.key)
            s_params, feats, diag = jax.lax.map(
                finish_per_run,
                (
                    runs.s_params,
                    new_params,
                    fractions,
                    runs.q_params,
                    runs.q_target,
                    runs.replay,
                    runs.hypers,
                    runs.diagnostics,
                    due,
                ),
            )
        else:
            args = (
                runs.s_params,
                runs.s_opt,
                runs.replay,
                runs.key,
                runs.hypers,
                runs.prior_terms,
                runs.diagnostics,
                runs.q_params,
                runs.q_target,
                due,
            )
            s_params, s_opt, terms, keys, feats, diag = jax.lax.map(per_run, args)
        replay = runs.replay.replace(data={**runs.replay.data, **feats}) if cached else runs.replay
        return runs.replace(
            s_params=s_params,
            s_target=s_params,
            s_opt=s_opt,
            prior_terms=terms,
            key=keys,
            replay=replay,
            diagnostics=diag,
            state_updates=runs.state_updates + due,
            next_state_update=runs.next_state_update + due * config.state_update_every,
        )

    def maybe_state_update(runs, probe):
        """ "map" / "vmap": every due run updates at the end of the step on which it fell due (`probe`: the probe
        set)."""
        due = due_runs(runs)
        vmapped = config.state_update_mode == "vmap"
        return run_if(jnp.any(due), lambda r: state_update_of(r, due, probe, vmapped), runs)

    def coalesced_state_update(runs, held, probe):
        """ "coalesce": the waiting runs' update when ``coalesce_release`` says so. `held` [R]: the runs that
        waited through this step (they are still due: nothing their being due depends on changed)."""
        due = due_runs(runs)
        cap = runs.hypers["max_state_updates"]
        later = (runs.episodes < runs.next_state_update) & may_update(
            runs.next_state_update, runs.state_updates, cap, config.episodes
        )
        eta = steps_to_due(runs.episodes, runs.next_state_update, runs.env_steps)
        release, wait = coalesce_release(due, held, runs.update_wait, later, eta, config.coalesce_wait_steps)
        runs = runs.replace(update_wait=wait)
        return run_if(release, lambda r: state_update_of(r, due, probe, True, config.coalesce_group), runs)

    return StateUpdates(maybe_state_update=maybe_state_update, coalesced_state_update=coalesced_state_update)


def run_if(pred, fn: Callable, x):
    """``fn(x)`` where the scalar `pred` holds, else `x`, as a ``while`` loop of one trip or none rather than a
    ``lax.cond``: a conditional's untaken branch copies into its outputs every value the taken one writes, here the
    runs' State-Net variables and cached replay states (about 68 copies and 56 MB in each lockstep step of the
    10-run default chunk on the GPU, and the loop then copied the conditional's outputs again), where a loop that
    makes no trip has nothing to write (what XLA makes of it on the GPU: BENCHMARKS.md, the section on copies in the
    training chunk). `fn` must return `x`'s structure, shapes and dtypes."""
    return jax.lax.while_loop(lambda c: c[0], lambda c: (jnp.zeros_like(c[0]), fn(c[1])), (pred, x))[1]


def grouped_steps(steps, runs, due, group: int, gates, fractions: tuple = priors.FRACTIONS, wide: int = 0):
    """The E gradient steps of the `due` runs [R] bool only -> ``steps``' results for every run [R] (a run not
    due keeps its State-Net params, optimiser, loss terms and key; its fractions are zero, and unused).

    The due runs, in run order, are gathered `group` at a time (their variables and replays) into one
    `group`-wide ``vmap`` of ``steps``, ceil(due / group) programs in a ``while`` loop, and their results
    scattered back; the last group is padded with an index past the runs, whose results are dropped. With
    `wide` W > `group` and at least W runs, the first of them are gathered W at a time instead, by a W-wide
    program in a loop of its own, as many as are at least half full (n // W, and one more where n % W > W / 2, for n
    due runs), and the rest `group` at a time: a wider program costs less per run (BENCHMARKS.md, hypotheses 24 and
    27), so a large release runs fewer, wider programs. Each group copies its runs' whole replays (the gradient
    steps sample from them). `gates(hypers)`: the loss's optional parts any of the group's runs needs
    (``StateLearning.gates``), passed to ``steps`` unbatched. `fractions`: the keys of ``steps``' fractions (f32
    scalars per run)."""
    n_runs = due.shape[0]
    group = min(group, n_runs)  # a wider program would compute only pad slots
    # a wide program only where the runs fill it: below W runs it would be one more program to compile for a gain
    # not measured (at 48 runs, BENCHMARKS.md, hypothesis 27), and at G runs or fewer the same width as the groups
    wide = wide if group < wide <= n_runs else 0
    order = jnp.argsort(~due, stable=True)  # the due runs first, in run order
    # the due runs' indices, then pads (an index past the runs) for the widest group that may start at any of them
    idx_all = jnp.concatenate([jnp.where(due[order], order, n_runs), jnp.full(max(wide, group), n_runs)])
    inputs = (runs.s_params, runs.s_opt, runs.replay, runs.key, runs.hypers)
    # the mask fractions' accumulator, built from their known keys (an eval_shape of `steps` would trace the whole
    # E-step update once more just for these shapes)
    zeros = {k: jnp.zeros((n_runs,), jnp.float32) for k in fractions}
    init = (runs.s_params, runs.s_opt, runs.prior_terms, zeros, runs.key)

    def groups_of(width, start):
        def one_group(g, acc):
            idx = jax.lax.dynamic_slice(idx_all, (start + g * width,), (width,))
            take = lambda a: a[jnp.minimum(idx, n_runs - 1)]  # a pad slot computes the last run's copy, then is dropped
            out = vmap_over_runs(steps, gates)(*jax.tree_util.tree_map(take, inputs))
            return jax.tree_util.tree_map(lambda a, v: a.at[idx].set(v, mode="drop"), acc, out)

        return one_group

    n_wide, n_narrow = group_counts(jnp.sum(due), group, wide)
    acc = jax.lax.fori_loop(0, n_wide, groups_of(wide, 0), init) if wide else init
    return jax.lax.fori_loop(0, n_narrow, groups_of(group, n_wide * wide), acc)


def group_counts(n_due, group: int, wide: int = 0):
    """How ``grouped_steps`` computes `n_due` runs -> (W-wide groups, `group`-wide groups): the wide groups that are
    at least half full (n // W, and one more where n % W > W / 2), then the rest `group` at a time (`wide` 0: none
    wide)."""
    n_wide = n_due // wide + (n_due % wide > wide // 2) if wide else 0
    return n_wide, -(-jnp.maximum(n_due - n_wide * wide, 0) // group)
