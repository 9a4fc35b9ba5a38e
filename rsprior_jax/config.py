"""Training configuration: static settings (shapes, counts) and dynamic hyperparameters.

Static settings fix shapes and the compiled program (a frozen, hashable dataclass);
dynamic hyperparameters (learning rates, gamma, epsilon, loss weights, tolerances) are a
pytree of arrays passed to the compiled program, so a sweep can vmap over them.
``rsprior_jax.options.build(preset, env=, set=, env_set=, hyper=)`` assembles both from a preset and
overrides, for every command line and the studies' catalogue (``rsprior_jax.drivers.experiments``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from rsprior_jax.networks import CONV_IMPLS, FUSIONS, MODALITIES
from rsprior_jax.priors import DEFAULT_WEIGHTS, KINDS

REPRESENTATIONS = ("priors", "true_pose", "end_to_end", "autoencoder")
STATE_UPDATED = ("priors", "autoencoder")  # representations whose State-Net has its own, scheduled updates
PAIR_FORWARDS = ("apart", "joint")
STATE_UPDATE_MODES = (
    "map",
    "vmap",
    "coalesce",
)  # how the due runs' State-Net updates run (TrainConfig.state_update_mode)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static training settings. Each field is one knob; defaults are the GPU preset."""

    env: str = "env1"
    """Registered arena name or path of an arena MJCF."""
    env_overrides: tuple = ()
    """(name, value) pairs passed to ``envs.make`` (e.g. (("n_beams", 40),))."""
    num_seeds: int = 10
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
    """'priors' (State-Net trained by the priors), 'true_pose' (Q-Net on x, y, cos, sin of yaw), 'end_to_end' (State-
    Net trained by the TD loss), 'autoencoder' (State-Net + decoder trained by reconstruction MSE on the priors'
    schedule).
    """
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
    """Keep the frozen State-Net's states in the replay (refreshed at each State-Net update), so DDQN updates do not
    rerun it.
    """
    refresh_batch_size: int = 4096
    """Observations per pass when the cached states are refreshed (the replay in ceil(N*capacity/this) sequential
    passes; more is faster and needs more memory).
    """
    refresh_successors: bool = True
    """The cached-state refresh takes a transition's next state from the state of the slot after it where that slot
    continues it (``buffer.continued``: its observation is the transition's next observation), and computes next
    observations' states only for the others (episode ends and each env's newest slot; all of them if they are more
    than an eighth of the replay). About half the refresh's State-Net passes; the same states where the State-Net's
    result does not depend on an image's place in its batch, else within float rounding. The default since
    2026-12-24 (False before): on one H200 the refresh took 0.611x the time, and a 48-run sweep's chunk 0.955x and
    0.912x (BENCHMARKS.md, hypothesis 28)."""
    conv_impl: str = "slices"
    """Convolutions of the State-Net update's gradient steps: 'lax' (nn.Conv), 'patches' (patches @ kernel, the patches
    taken by a patch convolution) or 'slices' (the same patches taken by strided slices, exact copies with a cheap
    backward pass, laid out in the kernel's order; the camera's first layer gathers them): the same parameters, and
    results within float rounding; the last two are a batched matmul under vmap over runs. Acting and the cached-state
    refresh use nn.Conv. The default since 2026-12-22 ('lax' before); on an H100 'slices' trained a seed to the same
    bits twice, 'lax' not."""
    pair_forward: str = "joint"
    """How a State-Net gradient step of the priors computes the states of its minibatch's B observations and their B
    next observations: 'apart', two passes of B through the State-Net; 'joint', one pass of 2B (the two halves
    concatenated). The network is per sample (no batch statistics), so the states are the same values; the
    gradient sums the two halves' contributions in one reduction instead of two, so the updates agree within float
    reassociation. One pass launches each of the network's kernels once per step instead of twice. 'joint' is the
    default since 2026-12-24 ('apart' before): on one H200 a 4-wide update took 0.885x the time, and a 48-run sweep's
    chunk 0.891x and 0.913x (BENCHMARKS.md, hypothesis 24)."""
    forward_conv_impl: str = "lax"
    """Convolutions of the State-Net's other passes (acting, the cached-state refresh, the evaluation, the
    diagnostics): one of ``conv_impl``'s forms. The same parameters, and states within float rounding of 'lax'
    (``networks.PatchConv``). 'slices' makes them a matmul of gathered patches, where 'lax' is cuDNN's convolution
    (on the GPU a float kernel without tensor cores for the camera's 3-channel first layer, the largest kernel of
    a chunk without an update; BENCHMARKS.md). A trained policy file computes with 'lax' whatever this was."""
    state_update_mode: str = "coalesce"
    """'map': a due State-Net update runs per due run, in turn; 'vmap': computed for all runs at once (kept by the due
    ones); 'coalesce': a due run waits, untouched (no env step, no DDQN update), until the other runs soon due
    are due too or it has waited ``coalesce_wait_steps``, then all waiting runs update in one vmapped program
    (the release rule is in ``rsprior_jax.schedule``). 'coalesce' changes when a run's update happens, not what it
    computes: with ``coalesce_group=0`` a run's results are those of 'vmap' bit for bit; with G > 0, and 'vmap'
    against 'map', they agree within the float reassociation of the update. The default since 2026-12-22 ('map'
    and 'lax' before): with G = 4 and 'slices', 1.15x those at 10 runs, 1.64x at 48 (one 'map' training; H100)."""
    coalesce_wait_steps: int = 150
    """'coalesce' mode: the most lockstep steps a due run waits for the others before the waiting runs update (0: no
    waiting, every due run updates at once, vmapped). A waiting run's steps are not env steps: its budget takes up
    to this many lockstep steps more per State-Net update (``schedule.chunk_limit``). 150 since 2026-12-24 (50
    before): more runs update together, the same results; on one H200 11-12% less chunk time for a 48-run sweep,
    1.09-1.12x the rate of a 10-run training (BENCHMARKS.md, hypotheses 20 and 21)."""
    coalesce_group: int = 4
    """'coalesce' mode: 0, a release computes every run's update in one vmapped program (kept by the waiting runs);
    G > 0, only the waiting runs', gathered G at a time into a G-wide vmapped program (ceil(waiting / G) of them;
    min(G, runs) wide). Other modes ignore it."""
    coalesce_wide_group: int = 16
    """'coalesce' mode with G > 0: W > G and at least W runs, a release also has a W-wide program, and its first
    groups are W wide where they are at least half full (``state_updates.grouped_steps``), the rest G wide; 0, any
    W <= G, or fewer than W runs (``make train``'s 10 seeds), every group is G wide. A wider program costs less per
    run, and a second program in the chunk compiles longer (the first chunk 6-10 s longer on one H200). W=16 is
    the default since 2026-12-24 (0 before): on one H200 a 48-run sweep of 1200 episodes spent 0.884x and 0.880x
    the chunk time (hypothesis 27), where at 300 episodes no gain showed (hypothesis 25)."""
    eval_episodes: int = 32
    """Greedy episodes per run in the final evaluation."""
    fusion: str = "rmsnorm"
    """How the State-Net's last layer combines its branches' n-dim predictions: 'concat' (as they are), 'layernorm'
    (each normalised to zero mean and unit variance over its n entries, no learned scale or shift: drops 2 of n
    degrees of freedom per branch) or 'rmsnorm' (each divided by its root-mean-square: drops only its scale). Per
    sample, deterministic, no new parameters. The default since 2026-12-21 is 'rmsnorm', chosen by the reliability
    study of the priors (results/method_study/PLAN.md, RESULTS.md); 'concat' (the paper's plain concatenation, the
    `paper` preset's) was the default before.
    """
    lidar_hidden: int = 0
    """Width of the LiDAR branch's dense layer; 0: the same as ``hidden``."""
    small_out_init: bool = False
    """Initialise the State-Net's last (fuse) layer kernel at 1e-2 of its usual (LeCun normal) scale, bias 0. An
    exactly zero kernel gives every observation the same state, where the gradient of every prior term is exactly 0
    (the priors would never move it), so this is the near-zero version of a zero-init.
    """
    probe_size: int = 1024
    """Observations in the fixed probe set of the arena (``rsprior_jax.probe``) that the per-update diagnostics and the
    state alignment read; half fit the ridge probe, half score it.
    """

    def validate(self):
        def bad(field, allowed):
            raise ValueError(f"config {field}={getattr(self, field)!r} is invalid; {allowed}.")

        for f in (
            "num_seeds",
            "num_envs",
            "episodes",
            "chunk_steps",
            "state_dim",
            "hidden",
            "batch_size",
            "updates_per_step",
            "target_period",
            "state_update_every",
            "state_update_steps",
            "state_batch_size",
            "refresh_batch_size",
            "eval_episodes",
            "probe_size",
        ):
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
        if self.forward_conv_impl not in CONV_IMPLS:
            bad("forward_conv_impl", f"use one of {CONV_IMPLS}")
        if self.pair_forward not in PAIR_FORWARDS:
            bad("pair_forward", f"use one of {PAIR_FORWARDS}")
        if self.state_update_mode not in STATE_UPDATE_MODES:
            bad("state_update_mode", f"use one of {STATE_UPDATE_MODES}")
        for name in ("coalesce_wait_steps", "coalesce_group", "coalesce_wide_group"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                bad(name, "it must be a non-negative integer")
        if self.representation not in REPRESENTATIONS:
            bad("representation", f"use one of {REPRESENTATIONS}")
        if self.prior_kind not in KINDS:
            bad("prior_kind", f"use one of {KINDS}")
        if self.modality not in MODALITIES:
            bad("modality", f"use one of {MODALITIES}")
        if self.fusion not in FUSIONS:
            bad("fusion", f"use one of {FUSIONS}")
        if not isinstance(self.lidar_hidden, int) or isinstance(self.lidar_hidden, bool) or self.lidar_hidden < 0:
            bad("lidar_hidden", "it must be a non-negative integer (0: the same as hidden)")
        if not isinstance(self.refresh_successors, bool):
            bad("refresh_successors", "it must be true or false")
        if not isinstance(self.small_out_init, bool):
            bad("small_out_init", "it must be true or false")
        if self.probe_size < 4:
            bad("probe_size", "the ridge probe needs at least 4 observations")
        for f in ("batch_size", "state_batch_size"):
            if getattr(self, f) > self.num_envs * self.buffer_capacity:
                bad(
                    f,
                    "it must not exceed the replay capacity "
                    f"num_envs*buffer_capacity={self.num_envs * self.buffer_capacity}",
                )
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
    # Options of the method, each off at its default (the results stay those of the plain method):
    dynamics_pair_frac=0.0,  # > 0: per minibatch, the change tolerance that puts this fraction of the valid
    # i != j pairs (smallest |dr_j - dr_i|) in the proportionality/repeatability mask (priors.pair_thresholds)
    causality_pair_frac=0.0,  # > 0: the difference tolerance that puts this fraction of the i != j pairs
    # (largest |r_j - r_i|) in the causality condition
    max_state_updates=0.0,  # > 0: no State-Net update after this many (0: unbounded)
    w_reg_sum=0.0,  # weight of the sum of the squared State-Net kernels (the authors': 0.001), beside w_reg's mean
    align_states=0.0,  # 1: after each State-Net update, the Procrustes map of the new probe states onto the old
    # is folded into the last layer (the Q-Net's input stays continuous); 0: off
    w_branch=0.0,  # weight of the same prior loss on each branch's own n-dim prediction (0: off)
)
# Hyperparameters that take only some values: (allowed, test).
_HYPER_RULES = {
    "eps": ("it must lie in [0, 1]", lambda v: v <= 1),
    "gamma": ("it must lie in [0, 1]", lambda v: v <= 1),
    "dynamics_pair_frac": ("it must lie in [0, 1]", lambda v: v <= 1),
    "causality_pair_frac": ("it must lie in [0, 1]", lambda v: v <= 1),
    "max_state_updates": ("it must be a whole number >= 0 (0: unbounded)", lambda v: v == int(v)),
    "align_states": ("it must be 0 (off) or 1 (on)", lambda v: v in (0.0, 1.0)),
}


def hypers(**overrides) -> dict[str, Any]:
    """Dynamic hyperparameters as a dict of float32 scalars (NumPy's: host values, so that checking or building them
    compiles and places nothing on a device); raises on unknown/bad values."""
    unknown = sorted(set(overrides) - set(DEFAULT_HYPERS))
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {', '.join(unknown)}; allowed: {', '.join(DEFAULT_HYPERS)}.")
    h = {**DEFAULT_HYPERS, **overrides}
    for k, v in h.items():
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"hyperparameter {k}={v!r} is not a number.") from None
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"hyperparameter {k}={v!r} is invalid; it must be a finite number >= 0.")
        if k in _HYPER_RULES and not _HYPER_RULES[k][1](v):
            raise ValueError(f"hyperparameter {k}={v!r} is invalid; {_HYPER_RULES[k][0]}.")
    return {k: np.float32(v) for k, v in h.items()}


# Config fields whose default changed: the value a stored config (run folder, sweep manifest, policy file) that
# predates the field ran with. A field missing from such a file takes this value, not today's default.
PREDATED_FIELDS = {
    "fusion": "concat",
    "conv_impl": "lax",
    "state_update_mode": "map",
    "coalesce_group": 0,
    "pair_forward": "apart",
    "coalesce_wide_group": 0,
    "refresh_successors": False,
}


PRESETS = {
    # One GPU: 10 seeds x 16 envs, the paper's 1200-episode budget per run.
    "default": TrainConfig(),
    # This 2-core CPU in a few minutes: small sensors, few episodes; learns little.
    "tiny": TrainConfig(
        num_seeds=2,
        num_envs=4,
        episodes=24,
        buffer_capacity=400,
        chunk_steps=25,
        batch_size=32,
        updates_per_step=1,
        target_period=50,
        random_episodes=8,
        state_update_every=8,
        state_update_steps=10,
        state_batch_size=32,
        eval_episodes=4,
        conv_impl="patches",  # faster State-Net updates on the CPU (BENCHMARKS.md)
        state_update_mode="map",  # the default's until 2026-12-22, which the CPU tests' reference runs were made with
        pair_forward="apart",  # the default's until 2026-12-24, as the CPU tests' reference runs were made
        refresh_successors=False,  # likewise (its states agree within rounding, not bit for bit)
        coalesce_wide_group=0,  # likewise, where a test runs 'coalesce'
        env_overrides=(("n_beams", 40), ("max_steps", 60)),
        probe_size=256,
    ),  # a smaller probe set: quicker to explore and to score on this CPU
    # The paper (Botteghi et al. 2020) and the authors' code where they are explicit; the rest as "default".
    # Hyperparameters it sets are in PRESET_HYPERS["paper"].
    "paper": TrainConfig(
        random_episodes=200,  # random episodes, then the first State-Net update at episode 200 ...
        state_update_every=200,  # ... and the second at 400 (PRESET_HYPERS: max_state_updates=2), then fixed
        # The authors train 20 epochs of the replay at batch 256 per update. Their single robot collects
        # about 200 episodes x ~130 steps = ~26k transitions by episode 200, and 20 epochs of that at batch
        # 256 is ~2000 steps; 2000 steps here (our replay is larger, 16 envs x 5000, so fewer epochs of it).
        state_update_steps=2000,
        state_batch_size=256,  # the authors' batch
        small_out_init=True,  # the authors' zero-init of the last layer, near zero (exact zero never learns)
        fusion="concat",  # the paper's plain concatenation of the two branches' predictions
        env_overrides=(("n_beams", 40),),  # the authors fed 40 LiDAR beams
    ),
}

# Hyperparameter defaults of a preset, on top of DEFAULT_HYPERS (``preset_hypers``).
PRESET_HYPERS: dict[str, dict] = {
    "paper": dict(
        max_state_updates=2,  # updates at episodes 200 and 400 only (the paper's comparison figure)
        # The authors' regularisation 0.001 * sum(w^2) replaces the mean-based term; the prior weights stay
        # the paper's (3, 15, 15, 15). The tolerances stay 0.05 / 0.05: the authors' 0.05 / 0.5 were set for
        # their reward's scale (they say they "need tuning" with another reward); in env1 the rewards of ordinary
        # steps span about 0.45 (random exploration), so 0.5 would leave only the crash and target pairs in causality.
        w_reg=0.0,
        w_reg_sum=0.001,
    ),
}


def preset_hypers(name: str, **overrides) -> dict[str, Any]:
    """``hypers`` with preset `name`'s defaults (``PRESET_HYPERS``) under `overrides`."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; use one of {', '.join(PRESETS)}.")
    return hypers(**{**PRESET_HYPERS.get(name, {}), **overrides})


def preset(name: str, **overrides) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; use one of {', '.join(PRESETS)}.")
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(f"unknown config option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(fields))}.")
    return PRESETS[name].replace(**overrides).validate()
