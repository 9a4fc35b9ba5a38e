"""What each State-Net update is measured by, and the alignment that keeps the Q-Net's input continuous.

``make_update_diagnostics(...)`` -> ``UpdateDiagnostics``. After each State-Net update a run measures
``DIAGNOSTICS`` on the arena's fixed probe set (``probe.probe_dataset``: the same observations for
every run, so runs and representations are comparable) and, with ``align_states``, folds the
Procrustes map of the new probe states onto the old into the State-Net's last layer
(``alignment``), so the states the Q-Net sees do not jump.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from rsprior_jax import alignment, buffer, probe
from rsprior_jax.bound_jit import Lazy
from rsprior_jax.config import TrainConfig
from rsprior_jax.envs import NavEnv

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


@dataclasses.dataclass(frozen=True)
class UpdateDiagnostics:
    probe_set: Callable  # () -> the arena's probe set {obs, pose, target, truth} (host arrays, explored once)
    probe_arrays: Callable  # () -> the probe set on the device (placed once): the `probe` argument of the others
    probe_bound: Callable  # () -> a bound_jit.Lazy of (probe_arrays(),): its shapes now, its arrays on first use
    probe_states: Callable  # (s_params, probe) -> Q-Net inputs [P, n] of the probe observations
    probe_r2: Callable  # (states [P, n], probe) -> {probe_r2_*: []}
    # (old, new, fractions, q_params, q_target, replay, hypers, probe) -> (params, DIAGNOSTICS)
    after_update: Callable


def make_update_diagnostics(
    config: TrainConfig, env: NavEnv, features: Callable, td_loss: Callable
) -> UpdateDiagnostics:
    """`features(s_params, obs, pose, target)`: the Q-Net input; `td_loss`: ``QLearning.td_loss``."""
    # The arena's fixed probe set, read by the diagnostics and the alignment, explored on first use. The programs
    # take it as an argument (`probe`, the arrays of ``probe_arrays``), not as a constant of theirs (``bound_jit``),
    # so the chunk compiles from its shapes while it is being explored.
    probe_cache, device_cache = {}, {}

    def layout(d):
        """``probe.probe_dataset``'s flat arrays (or ``probe_shapes``') as the programs read them."""
        return dict(obs={"camera": d["camera"], "lidar": d["lidar"]}, pose=d["pose"], target=d["target"],
                    truth=d["truth"])

    def probe_set():
        if not probe_cache:
            probe_cache.update(layout(probe.probe_dataset(env, config.probe_size)))
        return probe_cache

    def probe_arrays():
        if not device_cache:
            device_cache.update(jax.device_put(probe_set()))  # moved as they are: no program compiled for it
        return device_cache

    def probe_bound():
        return Lazy((layout(probe.probe_shapes(env, config.probe_size)),), lambda: (probe_arrays(),))

    def probe_states(s_params, data):
        """Q-Net inputs [P, n] of the probe observations `data` (``probe_arrays()``)."""
        return features(s_params, data["obs"], data["pose"], data["target"])

    def probe_r2(states, data):
        r2 = probe.standardised_r2(states, data["truth"], config.probe_size // 2)
        return {f"probe_r2_{k}": r2[i] for i, k in enumerate(probe.TARGETS)}

    def td_probe(s_params, q_params, q_target, replay, hypers):
        """The TD loss of one fixed replay minibatch, states computed by `s_params` (not read from the cache)."""
        batch = buffer.sample(replay, jax.random.PRNGKey(TD_PROBE_SEED), config.batch_size)
        return td_loss(q_params, q_target, dict(batch, s_params=s_params), hypers, use_cache=False)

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

    def after_update(old_params, new_params, fractions, q_params, q_target, replay, hypers, data):
        """The update's DIAGNOSTICS, and the params the run keeps (aligned onto the old when align_states is on);
        `data`: the probe set (``probe_arrays()``)."""
        old, new = probe_states(old_params, data), probe_states(new_params, data)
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
            **probe_r2(states, data),
        }
        return params, {k: diag[k].astype(jnp.float32) for k in DIAGNOSTICS}

    return UpdateDiagnostics(probe_set=probe_set, probe_arrays=probe_arrays, probe_bound=probe_bound,
                             probe_states=probe_states,
                             probe_r2=probe_r2, after_update=after_update)
