"""Training configuration: static settings (shapes, counts) and dynamic hyperparameters.

Static settings fix shapes and the compiled program (a frozen, hashable dataclass);
dynamic hyperparameters (learning rates, gamma, epsilon, loss weights, tolerances) are a
pytree of arrays passed to the compiled program, so a sweep can vmap over them.
``experiment(name)`` builds the named configurations of the SPEC's studies (``EXPERIMENTS``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp

from rsprior_jax.envs import EnvConfig, env_config
from rsprior_jax.networks import CONV_IMPLS, MODALITIES
from rsprior_jax.priors import DEFAULT_WEIGHTS, KINDS

REPRESENTATIONS = ("priors", "true_pose", "end_to_end", "autoencoder")
STATE_UPDATED = ("priors", "autoencoder")  # representations whose State-Net has its own, scheduled updates


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static training settings. Each field is one knob; defaults are the GPU preset."""

    env: str = "env1"
    """Registered arena name or path of an arena MJCF."""
    env_overrides: tuple = ()
    """(name, value) pairs passed to ``envs.make`` (e.g. (("n_beams", 40),))."""
    num_seeds: int = 3
    """Independent runs trained at once (each its own init, exploration and replay)."""
    num_envs: int = 16
    """Environments per run, stepped in lockstep."""
    episodes: int = 1200
    """Episode budget per run: a run stops learning once it has completed this many."""
    buffer_capacity: int = 5000
    """Replay time slots per environment (transitions per run = num_envs * capacity)."""
    chunk_steps: int = 100
    """Env steps per compiled chunk (the driver logs and checkpoints between chunks)."""
    representation: str = "priors"
    """'priors' (State-Net trained by the priors), 'true_pose' (Q-Net on x, y, cos, sin of yaw), 'end_to_end' (State-Net trained by the TD loss), 'autoencoder' (State-Net + decoder trained by reconstruction MSE on the priors' schedule)."""
    prior_kind: str = "reward"
    """'reward' (reward-shaped priors) or 'action' (Jonschkowski & Brock 2015)."""
    modality: str = "camera+lidar"
    state_dim: int = 5
    hidden: int = 64
    """Width of the State-Net branches' dense layers."""
    q_hidden: tuple = (64, 64)
    batch_size: int = 128
    """DDQN minibatch."""
    updates_per_step: int = 4
    """DDQN gradient steps per lockstep env step (of num_envs transitions)."""
    target_period: int = 250
    """Target-network copy period, in DDQN updates."""
    random_episodes: int = 50
    """Episodes of uniformly random actions before the first State-Net update."""
    state_update_every: int = 100
    """K: episodes between State-Net updates (after the first at random_episodes)."""
    state_update_steps: int = 300
    """Gradient steps of each State-Net update."""
    state_batch_size: int = 256
    """Prior-loss minibatch B (B x B pairs); for autoencoder, the reconstruction minibatch."""
    cache_features: bool = True
    """Keep the frozen State-Net's states in the replay (refreshed at each State-Net update), so DDQN updates do not rerun it."""
    refresh_batch_size: int = 4096
    """Observations per pass when the cached states are refreshed (the replay in ceil(N*capacity/this) sequential passes; more is faster and needs more memory)."""
    conv_impl: str = "lax"
    """Convolutions of the State-Net update's gradient steps: 'lax' (nn.Conv) or 'patches' (patches @ kernel: the same parameters and result; a batched matmul under vmap over runs). Acting and the cached-state refresh use nn.Conv."""
    state_update_mode: str = "map"
    """'map': a due State-Net update runs per due run, in turn; 'vmap': computed for all runs at once (kept by the due ones). 'map' is faster on both the CPU and the H100 (BENCHMARKS.md)."""
    eval_episodes: int = 32
    """Greedy episodes per run in the final evaluation."""

    def validate(self):
        def bad(field, allowed):
            raise ValueError(f"config {field}={getattr(self, field)!r} is invalid; {allowed}.")
        for f in ("num_seeds", "num_envs", "episodes", "chunk_steps", "state_dim", "hidden", "batch_size",
                  "updates_per_step", "target_period", "state_update_every", "state_update_steps",
                  "state_batch_size", "refresh_batch_size", "eval_episodes"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(f, "it must be a positive integer")
        if not isinstance(self.random_episodes, int) or self.random_episodes < 0:
            bad("random_episodes", "it must be a non-negative integer")
        if self.random_episodes < 1 and self.representation in STATE_UPDATED:
            bad("random_episodes", "the first State-Net update needs replay data, so it must be at least 1")
        if self.buffer_capacity < 2:
            bad("buffer_capacity", "it must be at least 2")
        if self.conv_impl not in CONV_IMPLS:
            bad("conv_impl", f"use one of {CONV_IMPLS}")
        if self.state_update_mode not in ("vmap", "map"):
            bad("state_update_mode", "use 'vmap' or 'map'")
        if self.representation not in REPRESENTATIONS:
            bad("representation", f"use one of {REPRESENTATIONS}")
        if self.prior_kind not in KINDS:
            bad("prior_kind", f"use one of {KINDS}")
        if self.modality not in MODALITIES:
            bad("modality", f"use one of {MODALITIES}")
        for f in ("batch_size", "state_batch_size"):
            if getattr(self, f) > self.num_envs * self.buffer_capacity:
                bad(f, f"it must not exceed the replay capacity num_envs*buffer_capacity={self.num_envs * self.buffer_capacity}")
        return self

    def replace(self, **kw) -> "TrainConfig":
        return dataclasses.replace(self, **kw)


DEFAULT_HYPERS = dict(
    lr_q=1e-3,
    lr_state=1e-3,
    gamma=0.95,  # 0.99 made a crash (-50) about as cheap as the discounted step penalties
    eps=0.1,  # held constant after the first State-Net update (before it: 1, uniform)
    huber_delta=1.0,
    reward_change_tol=0.05,
    reward_diff_tol=0.05,
    **DEFAULT_WEIGHTS,
)


def hypers(**overrides) -> dict[str, Any]:
    """Dynamic hyperparameters as a dict of float32 scalars; raises on unknown/bad values."""
    unknown = sorted(set(overrides) - set(DEFAULT_HYPERS))
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {', '.join(unknown)}; allowed: {', '.join(DEFAULT_HYPERS)}.")
    h = {**DEFAULT_HYPERS, **overrides}
    for k, v in h.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"hyperparameter {k}={v!r} is not a number.") from None
        if not v >= 0 or v != v:
            raise ValueError(f"hyperparameter {k}={v!r} is invalid; it must be a finite number >= 0.")
        if k in ("eps", "gamma") and v > 1:
            raise ValueError(f"hyperparameter {k}={v!r} is invalid; it must lie in [0, 1].")
    return {k: jnp.float32(v) for k, v in h.items()}


PRESETS = {
    # One GPU: 3 seeds x 16 envs, the paper's 1200-episode budget per run.
    "default": TrainConfig(),
    # This 2-core CPU in a few minutes: small sensors, few episodes; learns little.
    "tiny": TrainConfig(num_seeds=2, num_envs=4, episodes=24, buffer_capacity=400, chunk_steps=25,
                        batch_size=32, updates_per_step=1, target_period=50, random_episodes=8,
                        state_update_every=8, state_update_steps=10, state_batch_size=32, eval_episodes=4,
                        conv_impl="patches",  # on the CPU 2.3x faster State-Net updates (BENCHMARKS.md)
                        env_overrides=(("n_beams", 40), ("max_steps", 60))),
}


def preset(name: str, **overrides) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; use one of {', '.join(PRESETS)}.")
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown config option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}.")
    return PRESETS[name].replace(**overrides).validate()


# The runs of the SPEC's section 4. Each: what it is, and overrides of TrainConfig fields
# ("config"), env options ("env") and hyperparameters ("hypers") on top of a preset.
EXPERIMENTS: dict[str, dict] = {
    "priors_reward": dict(about="reward-shaped priors, camera+LiDAR, n=5, env1, distance reward (the default)"),
    "priors_action": dict(about="original priors (Jonschkowski & Brock 2015): pairs conditioned on actions",
                          config=dict(prior_kind="action")),
    "true_pose": dict(about="RL on the true pose (x, y, cos yaw, sin yaw)", config=dict(representation="true_pose")),
    "end_to_end": dict(about="end-to-end RL: State-Net trained by the TD loss", config=dict(representation="end_to_end")),
    "autoencoder": dict(about="State-Net trained as an autoencoder (reconstruction MSE) instead of priors",
                        config=dict(representation="autoencoder")),
    "modality_camera": dict(about="priors, camera only", config=dict(modality="camera")),
    "modality_lidar": dict(about="priors, LiDAR only", config=dict(modality="lidar")),
    **{f"state_dim_{n}": dict(about=f"priors, state dimension n={n}" + (" (as priors_reward)" if n == 5 else ""),
                              config=dict(state_dim=n)) for n in (2, 3, 5, 10, 100)},
    "reward_orientation": dict(about="priors, orientation reward 1 - exp(eta_2 |heading error|)",
                               env=dict(reward="orientation")),
    "two_targets": dict(about="priors, env1 with two targets (one drawn per episode)", config=dict(env="env1_two_targets")),
    **{f"arena_{e}": dict(about=f"priors in {e}" + (" (the sim-to-real transfer arena)" if e == "env4" else ""),
                          config=dict(env=e)) for e in ("env2", "env3", "env4", "env5")},
}

# SPEC section 4's studies -> the experiments each compares (env1's priors run is "priors_reward").
STUDIES: dict[str, tuple] = {
    "modalities": ("priors_reward", "modality_camera", "modality_lidar"),
    "priors": ("priors_reward", "priors_action"),
    "state_dim": tuple(f"state_dim_{n}" for n in (2, 3, 5, 10, 100)),
    "baselines": ("priors_reward", "true_pose", "end_to_end", "autoencoder"),
    "arenas": ("priors_reward", "arena_env2", "arena_env3", "arena_env4", "arena_env5"),
    "rewards": ("priors_reward", "reward_orientation"),
    "multi_target": ("two_targets",),
    "robustness": ("priors_reward",),
    "transfer": ("arena_env4",),
}


def experiment(name: str, preset: str = "default", **overrides) -> tuple[TrainConfig, dict[str, Any]]:
    """The named experiment on `preset` -> (TrainConfig, hyperparameters).

    ``overrides`` go by name to TrainConfig fields, env options or hyperparameters, e.g.
    ``experiment("two_targets", "tiny", num_seeds=1, n_beams=20, lr_q=3e-4)``; env options
    update the preset's ``env_overrides``.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; use one of {', '.join(EXPERIMENTS)}.")
    spec = EXPERIMENTS[name]
    fields = {f.name for f in dataclasses.fields(TrainConfig)} - {"env_overrides"}
    env_fields = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - fields - env_fields - set(DEFAULT_HYPERS))
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(unknown)} for experiment {name!r}; allowed: config fields "
                         f"{', '.join(sorted(fields))}; env options {', '.join(sorted(env_fields))}; "
                         f"hyperparameters {', '.join(DEFAULT_HYPERS)}.")
    pick = lambda keys: {k: v for k, v in overrides.items() if k in keys}
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}.")
    env_over = {**dict(PRESETS[preset].env_overrides), **spec.get("env", {}), **pick(env_fields)}
    env_config(**env_over)  # bad env options fail here, with their own sentence
    cfg = PRESETS[preset].replace(**spec.get("config", {}), **pick(fields), env_overrides=tuple(sorted(env_over.items())))
    return cfg.validate(), hypers(**{**spec.get("hypers", {}), **pick(DEFAULT_HYPERS)})
