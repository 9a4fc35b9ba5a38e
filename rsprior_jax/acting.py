"""One rollout of a Q-network policy from fresh starts: the final evaluation, the analysis and
the reproduction's checks all act through it.

``rollout`` resets `episodes` environments and steps them ``env.config.max_steps`` times with
greedy (or epsilon-greedy) actions. Only the first episode of each slot counts: once it ends
(reached, crashed or truncated), the slot's later steps are masked by ``live``. The lights can
be switched off for a window of steps, as the paper's robustness test did: the observation of
step t is dark while ``dark_start <= t < dark_start + dark_steps``.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from rsprior_jax import ddqn


def network_q(trainer, s_params, q_params) -> Callable:
    """``(obs, pose, target) -> (Q-values [B, A], Q-Net input [B, n])`` of one run's networks.

    `trainer` is a ``train.Trainer``; ``s_params`` / ``q_params`` are one run's (no run axis).
    """
    multi = trainer.env.num_targets > 1

    def q_fn(obs, pose, target):
        state = trainer.policy_features(s_params, obs, pose, target)
        return trainer.q_net.apply(q_params, state, target if multi else None), state

    return q_fn


def rollout(env, q_fn: Callable, key, episodes: int, *, epsilon=None, dark: tuple | None = None,
            record: bool = False) -> tuple[dict, dict]:
    """Act with ``q_fn`` in `episodes` fresh environments for the env's step limit (pure, jittable).

    ``q_fn(obs, pose, target) -> (q [E, A], state [E, n])``. ``epsilon``: None for greedy
    actions, else the chance of a uniform action (drawn from `key`). ``dark``: None, or
    ``(dark_start, dark_steps)`` (may be traced) of the lights-off window.

    Returns ``(totals, records)``. totals: per slot [E], over its first episode: return,
    length, reached, crashed. records (``record=True``; else {}): ``{name: [E, T, ...]}`` with
    T = the step limit: state [n] (the Q-Net input), pose and next_pose [3], distance,
    heading_error, target [2], action, reward, crashed, reached, live (the slot's first
    episode is still running at step t), dark (obs_t was dark).
    """
    k_reset, k_act = jax.random.split(key) if epsilon is not None else (key, None)
    if dark is None:
        states = jax.vmap(env.reset)(jax.random.split(k_reset, episodes))
        is_dark = None
    else:
        dark_start, dark_steps = dark
        is_dark = lambda t: (t >= dark_start) & (t < dark_start + dark_steps)
        states = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, episodes), is_dark(0))

    def body(carry, t):
        es, finished, ret, reached, crashed, length = carry
        q, state = q_fn(es.obs, es.info["pose"], es.target)
        if epsilon is None:
            action = jnp.argmax(q, -1)
        else:
            action = ddqn.epsilon_greedy(jax.random.fold_in(k_act, t), q, epsilon)
        stepping = es
        if is_dark is not None:  # the flag set before step t shades the observation that step t produces
            stepping = es.replace(lights_off=jnp.full(episodes, is_dark(t + 1)))
        new = jax.vmap(env.step)(stepping, action)
        live = ~finished
        ret = ret + live * new.reward
        length = length + live
        reached = reached | (live & new.info["reached"])
        crashed = crashed | (live & new.info["crashed"])
        out = {}
        if record:
            out = {"state": state, "pose": es.info["pose"], "next_pose": new.info["next_pose"],
                   "distance": es.info["distance"], "heading_error": es.info["heading_error"],
                   "target": es.target, "action": action, "reward": new.reward,
                   "crashed": new.info["crashed"], "reached": new.info["reached"], "live": live,
                   "dark": jnp.full(episodes, False if is_dark is None else is_dark(t))}
        finished = finished | new.terminated | new.truncated
        return (new, finished, ret, reached, crashed, length), out

    zeros_b = jnp.zeros(episodes, bool)
    carry = (states, zeros_b, jnp.zeros(episodes), zeros_b, zeros_b, jnp.zeros(episodes, jnp.int32))
    (_, _, ret, reached, crashed, length), records = jax.lax.scan(body, carry, jnp.arange(env.config.max_steps))
    totals = {"return": ret, "length": length, "reached": reached, "crashed": crashed}
    return totals, jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), records)


def evaluation(totals: dict) -> dict:
    """The final evaluation's numbers (scalars) from ``rollout``'s totals."""
    return {"eval_return": totals["return"].mean(), "eval_success": totals["reached"].mean(),
            "eval_crash": totals["crashed"].mean(), "eval_length": totals["length"].mean()}
