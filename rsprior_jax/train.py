"""The pure training program: ``make_train(config)`` -> ``Trainer`` with ``init`` and ``chunk``.

All runs (seeds, or sweep points) advance together: each run has its own environments,
replay, networks, optimisers, exploration and hyperparameters, stacked on a leading run
axis. One lockstep step of every run is:

    epsilon-greedy act -> env.step_batch over all runs' envs -> replay insert -> DDQN update(s)
    -> (when the run has completed its next K episodes) a State-Net update of E steps
       on replay data with the prior loss (or, for ``representation="autoencoder"``,
       the reconstruction loss of State-Net + decoder), after which the replay's cached
       states are recomputed (``cache_features``: DDQN updates read the frozen State-Net's
       states from the replay instead of rerunning it on every minibatch).

The State-Net's loss and gradient steps are ``state_learning``'s; when updates happen, ``schedule``'s.
After each State-Net update the run measures ``DIAGNOSTICS`` on the arena's fixed probe set
(``probe.probe_dataset``) and, with ``align_states``, folds the Procrustes map of the new states onto
the old into the State-Net's last layer (``alignment``), so the Q-Net's input stays continuous. The
method's options (quantile tolerances, ``max_state_updates``, ``w_reg_sum``, ``w_branch``,
``align_states``) are hyperparameters, 0 = off, and with all of them off the program computes exactly
what the plain method does (tested bit for bit).

The State-Net update sits behind a scalar ``lax.cond`` (any run due?), so it costs nothing
on the steps where no run is due. When some run is due, ``state_update_mode="map"`` (the
default) runs a per-run ``lax.cond`` inside a ``lax.map`` over runs, so only the due runs
pay, one after another; ``"vmap"`` computes the update for every run at once and keeps it
for the due ones (one wide program; slower where runs fall due at different steps, since
every run then computes every update: BENCHMARKS.md).

``"coalesce"`` makes the due runs' updates coincide without changing what any run computes,
only when (in lockstep time). A run that falls due (at the end of one of its steps) waits: on
the following lockstep steps its step is computed with the others' and dropped (its envs,
replay, key, networks, optimisers, counters and log stay exactly as they were; it takes no
env step and no DDQN update, and its ``env_steps`` does not count them). After each step the
release rule (``schedule.coalesce_release``) decides: the waiting runs are released when the oldest has
waited ``coalesce_wait_steps`` steps, or when no other run that will fall due later in its
budget is expected to before that deadline (its remaining episodes to the K-th at its own
episode rate so far, ``schedule.steps_to_due``). Finished runs, runs past ``max_state_updates`` and runs
far behind so never hold the others. On release all waiting runs update in one vmapped program
(as "vmap" computes it, with the gradient steps' convolutions as ``conv_impl`` says: "patches"
makes them a batched matmul) and step again from the next lockstep step. Runs that start
together with similar episode lengths reach their K-th episodes within a few steps of each
other, so most updates become one event. Each run's episode log is that of "vmap" bit for bit;
"vmap" and "map" differ only by the float reassociation of the vmapped update
(tests/test_coalesce.py). A run's budget takes up to ``coalesce_wait_steps`` more lockstep
steps per State-Net update (``schedule.chunk_limit``).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from rsprior_jax import acting, alignment, buffer, ddqn, probe, state_learning
from rsprior_jax.config import STATE_UPDATED, TrainConfig
from rsprior_jax.envs import EnvState, NavEnv, make
from rsprior_jax.networks import Decoder, QNet, StateNet, pose_features
from rsprior_jax.schedule import coalesce_release, may_update, steps_to_due
from rsprior_jax.sim.sensors import LIDAR_MAX_RANGE
from rsprior_jax.state_learning import PRIOR_TERMS

LOG_FIELDS = ("return", "length", "reached", "crashed", "env_step")
# Measured at each State-Net update, per run (RunState.diagnostics, NaN until the first; chunk metrics
# ["diagnostics"]). Probe states: the State-Net's states of the arena's fixed probe set (probe.probe_dataset).
#   dynamics_pair_frac, causality_pair_frac: fraction of the eligible pairs in the proportionality/repeatability
#     mask (valid i != j pairs) and in the causality mask (i != j pairs), mean over the update's gradient steps
#   state_norm_mean: mean |s| of the probe states the Q-Net gets (after the alignment when align_states is on)
#   state_std_min, state_std_max: smallest and largest per-dimension std of those probe states
#   drift_residual, drift_scale: Procrustes fit of the update's new probe states onto the old (before any
#     alignment): relative residual, and spread ratio new/old (alignment.procrustes)
#   td_jump: TD loss of one fixed replay minibatch right after the update minus right before it
#   probe_r2_*: held-out R^2 of a ridge read-out of probe.TARGETS from the probe states (probe.standardised_r2)
DIAGNOSTICS = (
    "dynamics_pair_frac",
    "causality_pair_frac",
    "state_norm_mean",
    "state_std_min",
    "state_std_max",
    "drift_residual",
    "drift_scale",
    "td_jump",
    *(f"probe_r2_{k}" for k in probe.TARGETS),
)
TD_PROBE_SEED = 7  # the fixed replay minibatch of td_jump


@struct.dataclass
class RunState:
    """One run. With a leading run axis R on every leaf, many runs."""

    env: EnvState  # [N]
    replay: buffer.ReplayState
    q_params: Any
    q_target: Any
    q_opt: Any
    # State-Net variables (unused for true_pose). For autoencoder they also hold the decoder's
    # params as collection "decoder": one optimiser covers both, and state_net.apply ignores it.
    s_params: Any
    s_target: Any  # State-Net target copy (end_to_end only; else equal to s_params)
    s_opt: Any
    key: jax.Array
    hypers: dict
    env_steps: jax.Array  # [] int32 lockstep steps taken
    q_updates: jax.Array  # [] int32
    episodes: jax.Array  # [] int32 completed episodes (capped at the budget)
    state_updates: jax.Array  # [] int32
    next_state_update: jax.Array  # [] int32 episode count that triggers the next update
    episode_log: dict  # LOG_FIELDS -> [episodes]
    prior_terms: dict  # PRIOR_TERMS -> last State-Net update's loss terms (autoencoder: all in "total")
    diagnostics: dict  # DIAGNOSTICS -> [] float32 of the last State-Net update (NaN before the first)
    # [] int32 "coalesce" mode: lockstep steps this run has waited for its pending State-Net update (0 on the
    # step it fell due); -1: none pending (always -1 in the other modes)
    update_wait: jax.Array


def init_args(config: TrainConfig, hypers: dict, seed: int) -> tuple:
    """``Trainer.init``'s arguments: one key per run from ``seed``, the hyperparameters broadcast to the runs."""
    R = config.num_seeds
    keys = jax.random.split(jax.random.PRNGKey(seed), R)
    return keys, {k: jnp.broadcast_to(jnp.float32(v), (R,)) for k, v in hypers.items()}


def _adam(learning_rate):
    return optax.chain(optax.clip_by_global_norm(10.0), optax.adam(learning_rate))


@dataclasses.dataclass(frozen=True)
class Trainer:
    config: TrainConfig
    env: NavEnv
    init: Callable  # (keys [R], hypers {k: [R]}) -> RunState [R]
    chunk: Callable  # RunState [R] -> (RunState [R], metrics {k: [R]}), jitted, donates its input
    evaluate: Callable  # (RunState [R], key) -> {k: [R]}
    policy_features: Callable  # (s_params, obs, pose, target) -> Q-Net input [B, n]
    state_net: StateNet
    q_net: QNet
    state_loss: Callable  # (s_params, batch, hypers) -> (loss, terms); batch from sample_state_batch
    sample_state_batch: Callable  # (replay, key) -> a State-Net training minibatch
    state_update: Callable  # (s_params, s_opt, replay, key, hypers) -> (s_params, s_opt, terms): one run's E steps
    refresh_features: Callable  # (s_params, replay) -> {"feat", "next_feat"}: one run's cached states recomputed
    probe_scores: Callable = None  # RunState [R] -> {probe_r2_*: [R]}: the probe R^2 of any representation, now


def make_train(config: TrainConfig) -> Trainer:
    config.validate()
    env = make(config.env, **dict(config.env_overrides))
    multi = env.num_targets > 1
    N, R = config.num_envs, config.num_seeds
    rep = config.representation
    # A frozen State-Net's states are kept in the replay (refreshed after each State-Net update),
    # so DDQN updates read them instead of running the State-Net on every minibatch.
    cached = config.cache_features and rep in STATE_UPDATED
    state_net = StateNet(
        config.state_dim,
        config.modality,
        config.hidden,
        LIDAR_MAX_RANGE,
        fusion=config.fusion,
        lidar_hidden=config.lidar_hidden,
        small_out_init=config.small_out_init,
    )
    # The State-Net update's gradient steps may compute the same convolutions another way (conv_impl).
    state_net_update = state_net.clone(conv_impl=config.conv_impl)
    q_net = QNet(env.num_actions, tuple(config.q_hidden))
    obs_spec = env.observation_spec()
    decoder = Decoder(obs_spec["camera"].shape[:2], obs_spec["lidar"].shape[0], config.modality, config.hidden)
    q_tx = optax.inject_hyperparams(_adam)(learning_rate=1e-3)
    s_tx = optax.inject_hyperparams(_adam)(learning_rate=1e-3)

    def features(s_params, obs, pose, target):
        """Q-Net input [B, n] from observations (or the true pose for the baseline)."""
        if rep == "true_pose":
            return pose_features(pose)
        return state_net.apply(s_params, obs["camera"], obs["lidar"], target if multi else None)

    def q_values(q_params, feats, target):
        return q_net.apply(q_params, feats, target if multi else None)

    def transition_example():
        obs = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), obs_spec)
        f32, b = jnp.zeros((), jnp.float32), jnp.zeros((), bool)
        out = dict(
            obs=obs,
            next_obs=obs,
            action=jnp.zeros((), jnp.int32),
            reward=f32,
            terminated=b,
            truncated=b,
            pose=jnp.zeros(3),
            next_pose=jnp.zeros(3),
            target=jnp.zeros(2),
        )
        if cached:
            out.update(feat=jnp.zeros(config.state_dim), next_feat=jnp.zeros(config.state_dim))
        return out

    def refresh_features(s_params, replay):
        """The replay's cached states {feat, next_feat} [N, capacity, n] under `s_params`."""
        data = replay.data
        flat = lambda x: x.reshape(-1, *x.shape[2:])

        def one(item):
            obs, target = item
            return features(s_params, jax.tree_util.tree_map(lambda x: x[None], obs), None, target[None])[0]

        target = flat(data["target"])
        out = {}
        for name, key in (("feat", "obs"), ("next_feat", "next_obs")):
            obs = jax.tree_util.tree_map(flat, data[key])
            f = jax.lax.map(one, (obs, target), batch_size=min(config.refresh_batch_size, target.shape[0]))
            out[name] = f.reshape(*data["target"].shape[:2], config.state_dim)
        return out

    def init_one(key, hypers):
        k_env, k_s, k_q, k_run = jax.random.split(key, 4)
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, N))
        obs1 = jax.tree_util.tree_map(lambda x: x[:1], env_state.obs)
        tgt1 = env_state.target[:1]
        s_params = state_net.init(k_s, obs1["camera"], obs1["lidar"], tgt1 if multi else None)
        feats = features(s_params, obs1, env_state.info["pose"][:1], tgt1)
        if rep == "autoencoder":  # fold_in keeps the other representations' key streams as they were
            s_params = {**s_params, "decoder": decoder.init(jax.random.fold_in(k_s, 1), feats)["params"]}
        q_params = q_net.init(k_q, feats, tgt1 if multi else None)
        q_opt = q_tx.init(q_params if rep != "end_to_end" else (s_params, q_params))
        q_opt.hyperparams["learning_rate"] = hypers["lr_q"]
        s_opt = s_tx.init(s_params)
        s_opt.hyperparams["learning_rate"] = hypers["lr_state"]
        i0 = jnp.zeros((), jnp.int32)
        log = {
            f: jnp.zeros((config.episodes,), jnp.int32 if f in ("length", "env_step") else jnp.float32)
            for f in LOG_FIELDS
        }
        prior_terms = {k: jnp.zeros((), jnp.float32) for k in PRIOR_TERMS}
        diagnostics = {k: jnp.full((), jnp.nan, jnp.float32) for k in DIAGNOSTICS}
        return RunState(
            env=env_state,
            replay=buffer.init(transition_example(), N, config.buffer_capacity),
            q_params=q_params,
            q_target=q_params,
            q_opt=q_opt,
            s_params=s_params,
            s_target=s_params,
            s_opt=s_opt,
            key=k_run,
            hypers=hypers,
            env_steps=i0,
            q_updates=i0,
            episodes=i0,
            state_updates=i0,
            next_state_update=jnp.int32(config.random_episodes),
            episode_log=log,
            prior_terms=prior_terms,
            diagnostics=diagnostics,
            update_wait=jnp.int32(-1),
        )

    def td_loss_fn(params, target_params, batch, h, use_cache=True):
        if rep == "end_to_end":
            (s_p, q_p), (s_t, q_t) = params, target_params
        else:
            s_p = s_t = None
            q_p, q_t = params, target_params
        s_p = batch["s_params"] if s_p is None else s_p
        s_t = batch["s_params"] if s_t is None else s_t
        tgt = batch["target"]
        if cached and use_cache:
            feats = batch["feat"]
            next_online_f = next_target_f = batch["next_feat"]
        else:
            feats = features(s_p, batch["obs"], batch["pose"], tgt)
            next_online_f = features(s_p, batch["next_obs"], batch["next_pose"], tgt)
            next_target_f = features(s_t, batch["next_obs"], batch["next_pose"], tgt)
        q = q_values(q_p, feats, tgt)
        next_online = q_values(q_p, next_online_f, tgt)
        next_target = q_values(q_t, next_target_f, tgt)
        target = ddqn.double_q_target(
            jax.lax.stop_gradient(next_online), next_target, batch["reward"], batch["terminated"], h["gamma"]
        )
        loss, _ = ddqn.td_loss(q, batch["action"], target, h["huber_delta"])
        return loss

    def q_update(run: RunState, key, go=None):
        """One DDQN gradient step (skipped until the replay holds a batch, after the budget, or where ``go`` is
        False: a run waiting for its State-Net update)."""
        batch = buffer.sample(run.replay, key, config.batch_size)
        s_params = jax.lax.stop_gradient(run.s_params)
        batch = dict(batch, s_params=s_params)
        if rep == "end_to_end":
            params, target = (run.s_params, run.q_params), (run.s_target, run.q_target)
        else:
            params, target = run.q_params, run.q_target
        loss, grads = jax.value_and_grad(td_loss_fn)(params, target, batch, run.hypers)
        updates, opt = q_tx.update(grads, run.q_opt, params)
        new_params = optax.apply_updates(params, updates)
        active = (buffer.num_transitions(run.replay) >= config.batch_size) & (run.episodes < config.episodes)
        if go is not None:
            active = active & go
        keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, old)
        new_params, opt = keep(new_params, params), keep(opt, run.q_opt)
        n_updates = run.q_updates + active.astype(jnp.int32)
        new_target = ddqn.hard_target_update(new_params, target, n_updates, config.target_period)
        new_target = keep(new_target, target)
        if rep == "end_to_end":
            run = run.replace(
                s_params=new_params[0], q_params=new_params[1], s_target=new_target[0], q_target=new_target[1]
            )
        else:
            run = run.replace(q_params=new_params, q_target=new_target)
        return run.replace(q_opt=opt, q_updates=n_updates), jnp.where(active, loss, 0.0), active

    def act(run: RunState):
        """Epsilon-greedy actions [N] of one run's envs, their Q-Net inputs, and the run's keys for its learning."""
        key, k_act, k_q = jax.random.split(run.key, 3)
        es = run.env
        feats = features(run.s_params, es.obs, es.info["pose"], es.target)
        q = q_values(run.q_params, feats, es.target)
        eps = jnp.where(run.episodes >= config.random_episodes, run.hypers["eps"], 1.0)
        return ddqn.epsilon_greedy(k_act, q, eps), feats, key, k_q

    def insert_if(replay, transition, go):
        """``buffer.insert`` where ``go``; else the replay as it was (its head slot rewritten with what it held:
        a select of one time slot, not of the whole replay)."""
        head = lambda store: jax.lax.dynamic_index_in_dim(store, replay.head, axis=1, keepdims=False)
        kept = jax.tree_util.tree_map(
            lambda x, store: jnp.where(go, jnp.asarray(x).astype(store.dtype), head(store)), transition, replay.data
        )
        out = buffer.insert(replay, kept)
        return out.replace(head=jnp.where(go, out.head, replay.head), count=jnp.where(go, out.count, replay.count))

    def learn(run: RunState, new: EnvState, action, feats, key, k_q, go=None):
        """The run's transition into its replay, its episode log, its DDQN updates. ``go`` ([] bool, "coalesce"
        mode): False leaves the run exactly as it was (a run waiting for its State-Net update takes no step)."""
        es = run.env
        transition = dict(
            obs=es.obs,
            next_obs=new.next_obs,
            action=action,
            reward=new.reward,
            terminated=new.terminated,
            truncated=new.truncated,
            pose=es.info["pose"],
            next_pose=new.info["next_pose"],
            target=es.target,
        )
        if cached:
            transition.update(
                feat=feats, next_feat=features(run.s_params, new.next_obs, new.info["next_pose"], es.target)
            )
        if go is None:
            replay = buffer.insert(run.replay, transition)
        else:
            replay = insert_if(run.replay, transition, go)
            new = jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, es)
            key = jnp.where(go, key, run.key)

        done = new.terminated | new.truncated
        if go is not None:
            done = done & go
        idx = run.episodes + jnp.cumsum(done) - 1
        record = done & (idx < config.episodes)
        slot = jnp.where(record, idx, config.episodes)  # out of range -> dropped
        values = {
            "return": new.info["episode_return"],
            "length": new.info["episode_length"],
            "reached": new.info["reached"].astype(jnp.float32),
            "crashed": new.info["crashed"].astype(jnp.float32),
            "env_step": jnp.full((N,), run.env_steps + 1, jnp.int32),
        }
        log = {
            f: run.episode_log[f].at[slot].set(values[f].astype(run.episode_log[f].dtype), mode="drop")
            for f in LOG_FIELDS
        }
        episodes = jnp.minimum(run.episodes + jnp.sum(done), config.episodes)
        steps = run.env_steps + (1 if go is None else go.astype(jnp.int32))  # a waiting run's env did not step
        run = run.replace(env=new, replay=replay, key=key, env_steps=steps, episode_log=log, episodes=episodes)
        losses = []
        for k in jax.random.split(k_q, config.updates_per_step):
            run, loss, active = q_update(run, k, go)
            losses.append(loss)
        rec = record.astype(jnp.float32)
        metrics = {
            "episodes_done": jnp.sum(rec),
            "return_sum": jnp.sum(rec * values["return"]),
            "reached_sum": jnp.sum(rec * values["reached"]),
            "crashed_sum": jnp.sum(rec * values["crashed"]),
            "td_loss_sum": sum(losses),
            "td_updates": active.astype(jnp.float32) * config.updates_per_step,
        }
        return run, metrics

    learning = state_learning.make_state_learning(config, state_net_update, decoder, s_tx, multi)

    def state_update_one(s_params, s_opt, replay, key, hypers):
        """E gradient steps of the State-Net loss, each on a fresh replay minibatch."""
        return learning.update_steps(s_params, s_opt, replay, key, hypers)[:3]

    # The arena's fixed probe set (a constant of the program), read by the diagnostics and the alignment;
    # explored here for the representations with State-Net updates, on first use for the others.
    probe_cache = {}

    def probe_set():
        if not probe_cache:
            data = probe.probe_dataset(env, config.probe_size)
            probe_cache.update(
                obs={"camera": data["camera"], "lidar": data["lidar"]},
                pose=data["pose"],
                target=data["target"],
                truth=data["truth"],
            )
        return probe_cache

    if rep in STATE_UPDATED:
        probe_set()

    def probe_states(s_params):
        """Q-Net inputs [P, n] of the probe observations."""
        data = jax.tree_util.tree_map(jnp.asarray, probe_set())
        return features(s_params, data["obs"], data["pose"], data["target"])

    def probe_r2(states):
        r2 = probe.standardised_r2(states, jnp.asarray(probe_set()["truth"]), config.probe_size // 2)
        return {f"probe_r2_{k}": r2[i] for i, k in enumerate(probe.TARGETS)}

    def td_probe(s_params, q_params, q_target, replay, hypers):
        """The TD loss of one fixed replay minibatch, states computed by `s_params` (not read from the cache)."""
        batch = buffer.sample(replay, jax.random.PRNGKey(TD_PROBE_SEED), config.batch_size)
        return td_loss_fn(q_params, q_target, dict(batch, s_params=s_params), hypers, use_cache=False)

    def align(s_params, rot, t):
        """`s_params` whose states are the old ones mapped by ``s @ rot + t`` (the autoencoder's decoder
        takes the inverse map on its input, so its reconstructions stay the same)."""
        fuse = s_params["params"]["fuse"]
        kernel, bias = alignment.fold_into_dense(fuse["kernel"], fuse["bias"], rot, t)
        out = {**s_params, "params": {**s_params["params"], "fuse": {**fuse, "kernel": kernel, "bias": bias}}}
        if "decoder" in s_params:
            dec = dict(s_params["decoder"])
            for name in ("camera_dense", "lidar_dense"):
                if name in dec:
                    k, b = alignment.fold_into_input(dec[name]["kernel"], dec[name]["bias"], rot, t)
                    dec[name] = {**dec[name], "kernel": k, "bias": b}
            out["decoder"] = dec
        return out

    def after_update(old_params, new_params, fractions, q_params, q_target, replay, hypers):
        """The update's DIAGNOSTICS, and the params the run keeps (aligned onto the old when align_states is on)."""
        old, new = probe_states(old_params), probe_states(new_params)
        rot, t, residual, scale_ratio = alignment.procrustes(new, old)
        on = hypers["align_states"] > 0
        params = jax.tree_util.tree_map(lambda a, b: jnp.where(on, a, b), align(new_params, rot, t), new_params)
        states = jnp.where(on, alignment.apply(new, rot, t), new)
        std = jnp.std(states, 0)
        td_before = td_probe(old_params, q_params, q_target, replay, hypers)
        td_after = td_probe(params, q_params, q_target, replay, hypers)
        diag = {
            **fractions,
            "state_norm_mean": jnp.mean(jnp.linalg.norm(states, axis=-1)),
            "state_std_min": jnp.min(std),
            "state_std_max": jnp.max(std),
            "drift_residual": residual,
            "drift_scale": scale_ratio,
            "td_jump": td_after - td_before,
            **probe_r2(states),
        }
        return params, {k: diag[k].astype(jnp.float32) for k in DIAGNOSTICS}

    def due_runs(runs: RunState):
        """[R] bool: the run has completed its next K episodes (and may still update)."""
        cap = runs.hypers["max_state_updates"]
        return (runs.episodes >= runs.next_state_update) & may_update(
            runs.next_state_update, runs.state_updates, cap, config.episodes
        )

    def state_update_of(runs: RunState, due, vmapped: bool):
        """The State-Net update of the `due` runs [R] bool: per due run in turn (``lax.map`` of a ``lax.cond``),
        or with its E gradient steps computed for every run at once by one vmapped program (kept by the due
        ones) and the rest (diagnostics, alignment, cached-state refresh: large batches through the State-Net,
        which under vmap would be grouped convolutions) per due run in turn."""

        def steps(s_params, s_opt, replay, key, hypers):
            k_use, k_next = jax.random.split(key)
            return (*learning.update_steps(s_params, s_opt, replay, k_use, hypers), k_next)

        def finish(s_params, new_params, fractions, q_params, q_target, replay, hypers):
            new_params, diag = after_update(s_params, new_params, fractions, q_params, q_target, replay, hypers)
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

        if vmapped:  # the gradient steps: one wide program instead of R narrow ones
            new_params, s_opt, terms, fractions, keys = jax.vmap(steps)(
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

    def maybe_state_update(runs: RunState):
        """ "map" / "vmap": every due run updates at the end of the step on which it fell due."""
        due = due_runs(runs)
        vmapped = config.state_update_mode == "vmap"
        return jax.lax.cond(jnp.any(due), lambda r: state_update_of(r, due, vmapped), lambda r: r, runs)

    def coalesced_state_update(runs: RunState, held):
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
        return jax.lax.cond(release, lambda r: state_update_of(r, due, True), lambda r: r, runs)

    def env_step(runs, actions):
        """Every run's envs stepped as one flat batch [R * N]: ``step_batch`` gathers the restarts
        of all runs together (under a vmap over runs its ``lax.cond`` would run both branches)."""
        flat = lambda x: x.reshape(-1, *x.shape[2:])
        states = jax.tree_util.tree_map(flat, runs.env)
        new = env.step_batch(states, actions.reshape(-1))
        return jax.tree_util.tree_map(lambda x: x.reshape(actions.shape[0], N, *x.shape[1:]), new)

    coalesce = config.state_update_mode == "coalesce" and rep in STATE_UPDATED

    def step(runs, _):
        actions, feats, keys, k_q = jax.vmap(act)(runs)
        new = env_step(runs, actions)
        if coalesce:  # a run with a pending State-Net update waits: its step is computed and dropped
            held = runs.update_wait >= 0
            runs, metrics = jax.vmap(learn)(runs, new, actions, feats, keys, k_q, ~held)
            return coalesced_state_update(runs, held), metrics
        runs, metrics = jax.vmap(learn)(runs, new, actions, feats, keys, k_q)
        if rep in STATE_UPDATED:
            runs = maybe_state_update(runs)
        return runs, metrics

    def chunk(runs):
        runs, metrics = jax.lax.scan(step, runs, None, length=config.chunk_steps)
        metrics = jax.tree_util.tree_map(lambda m: jnp.sum(m, 0), metrics)
        metrics["prior_terms"] = runs.prior_terms
        metrics["diagnostics"] = runs.diagnostics
        return runs, metrics

    def init(keys, hypers):
        return jax.vmap(init_one)(keys, hypers)

    @jax.jit
    def probe_scores(s_params):
        return jax.vmap(lambda p: probe_r2(probe_states(p)))(s_params)

    def evaluate_one(run: RunState, key):
        """Greedy episodes from fresh starts, one per env slot; first episode of each slot counts."""

        def q_fn(obs, pose, target):
            feats = features(run.s_params, obs, pose, target)
            return q_values(run.q_params, feats, target), feats

        totals, _ = acting.rollout(env, q_fn, key, config.eval_episodes)
        return acting.evaluation(totals)

    def evaluate(runs, key):
        return jax.vmap(evaluate_one)(runs, jax.random.split(key, R))

    return Trainer(
        config=config,
        env=env,
        init=jax.jit(init),
        chunk=jax.jit(chunk, donate_argnums=0),
        evaluate=jax.jit(evaluate),
        policy_features=features,
        state_net=state_net,
        q_net=q_net,
        state_loss=learning.loss,
        sample_state_batch=learning.sample_batch,
        state_update=state_update_one,
        refresh_features=refresh_features,
        probe_scores=lambda runs: (probe_set(), probe_scores(runs.s_params))[1],
    )
