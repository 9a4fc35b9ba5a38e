"""Greedy rollouts of trained runs that record the learned state and the ground truth.

The rollout follows ``evaluate_one`` of ``rsprior_jax.train``: fresh starts, one episode
per slot, greedy actions, the first episode of each slot counts (later steps are masked by
``live``). It can switch the lights off for a window of steps, as the paper's robustness
test did: ``obs`` at step t is dark while ``dark_start <= t < dark_start + dark_steps``.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax.train import Trainer

GROUND_TRUTH = ("x", "y", "cos_theta", "sin_theta", "distance", "heading_error")
"""Ground-truth columns of ``samples``; target_x and/or target_y follow where the rollouts' targets differ in them."""
POSE_COLUMNS = 4
"""The first columns (x, y, cos, sin of the heading): the ground truth of KNN-MSE."""


def make_rollout(trainer: Trainer, episodes: int) -> Callable:
    """A jitted ``(s_params [R], q_params [R], keys [R], dark_start, dark_steps) -> records``.

    Records are ``{name: [R, E, T, ...]}`` with E = `episodes`, T = the env's step limit:
    state [n] (the State-Net output, or the pose features for 'true_pose'), pose and
    next_pose [3], distance, heading_error, target [2], action, reward, crashed, reached,
    live (the slot's first episode is still running at step t), dark (obs_t was dark).
    """
    env = trainer.env
    multi = env.num_targets > 1

    def one(s_params, q_params, key, dark_start, dark_steps):
        def dark(t):
            return (t >= dark_start) & (t < dark_start + dark_steps)

        start = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, episodes), dark(0))

        def body(carry, t):
            es, finished = carry
            state = trainer.policy_features(s_params, es.obs, es.info["pose"], es.target)
            q = trainer.q_net.apply(q_params, state, es.target if multi else None)
            action = jnp.argmax(q, -1)
            # The flag set before step t shades the observation that step t produces.
            new = jax.vmap(env.step)(es.replace(lights_off=jnp.full(episodes, dark(t + 1))), action)
            record = {"state": state, "pose": es.info["pose"], "next_pose": new.info["next_pose"],
                      "distance": es.info["distance"], "heading_error": es.info["heading_error"],
                      "target": es.target, "action": action, "reward": new.reward,
                      "crashed": new.info["crashed"], "reached": new.info["reached"], "live": ~finished,
                      "dark": jnp.full(episodes, dark(t))}
            return (new, finished | new.terminated | new.truncated), record

        _, records = jax.lax.scan(body, (start, jnp.zeros(episodes, bool)), jnp.arange(env.config.max_steps))
        return jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), records)

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None, None)))


def collect(rollout: Callable, runs, key, dark: tuple[int, int] = (0, 0)) -> dict:
    """Run `rollout` (from ``make_rollout``) for every run of `runs`; numpy records [R, E, T, ...]."""
    R = jax.tree_util.tree_leaves(runs.q_params)[0].shape[0]
    records = rollout(runs.s_params, runs.q_params, jax.random.split(key, R), jnp.int32(dark[0]), jnp.int32(dark[1]))
    return jax.tree_util.tree_map(np.asarray, records)


def samples(records: dict, run: int) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """The live steps of one run -> (states [N, n], ground truth [N, G], ground-truth names)."""
    live = records["live"][run]
    pose = records["pose"][run][live].astype(np.float64)
    columns = [pose[:, 0], pose[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2]),
               records["distance"][run][live], records["heading_error"][run][live]]
    names = GROUND_TRUTH
    target = records["target"][run][live]
    for axis, name in enumerate(("target_x", "target_y")):
        if np.ptp(target[:, axis]) > 0:  # a constant column would count as "uncorrelated"
            columns.append(target[:, axis])
            names += (name,)
    return records["state"][run][live].astype(np.float64), np.stack(columns, -1).astype(np.float64), names


def outcomes(records: dict) -> dict:
    """Per run [R]: success rate, crash rate and mean return of the recorded episodes."""
    live = records["live"]
    return {"success": np.any(records["reached"] & live, -1).mean(-1),
            "crash": np.any(records["crashed"] & live, -1).mean(-1),
            "return": np.sum(records["reward"] * live, -1).mean(-1)}
