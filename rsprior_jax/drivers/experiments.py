"""The paper's studies as named runs: ``EXPERIMENTS``, ``STUDIES`` and ``experiment(name, preset)``.

Each experiment is what it is (``about``) and its overrides of TrainConfig fields
(``config``), env options (``env``) and hyperparameters (``hypers``) on top of a preset; a
study compares some of them. Only the reproduction and its report read this catalogue.
"""

from __future__ import annotations

from typing import Any

from rsprior_jax import config as C

EXPERIMENTS: dict[str, dict] = {
    "priors_reward": dict(about="reward-shaped priors, camera+LiDAR, n=5, env1, distance reward (the default)"),
    "priors_action": dict(about="original priors (Jonschkowski & Brock 2015): pairs conditioned on actions",
                          config=dict(prior_kind="action")),
    "true_pose": dict(about="RL on the true pose (x, y, cos yaw, sin yaw)", config=dict(representation="true_pose")),
    "end_to_end": dict(about="end-to-end RL: State-Net trained by the TD loss",
                       config=dict(representation="end_to_end")),
    "autoencoder": dict(about="State-Net trained as an autoencoder (reconstruction MSE) instead of priors",
                        config=dict(representation="autoencoder")),
    "modality_camera": dict(about="priors, camera only", config=dict(modality="camera")),
    "modality_lidar": dict(about="priors, LiDAR only", config=dict(modality="lidar")),
    **{f"state_dim_{n}": dict(about=f"priors, state dimension n={n}" + (" (as priors_reward)" if n == 5 else ""),
                              config=dict(state_dim=n)) for n in (2, 3, 5, 10, 100)},
    "reward_orientation": dict(about="priors, orientation reward 1 - exp(eta_2 |heading error|)",
                               env=dict(reward="orientation")),
    "two_targets": dict(about="priors, env1 with two targets (one drawn per episode)",
                        config=dict(env="env1_two_targets")),
    **{f"arena_{e}": dict(about=f"priors in {e}" + (" (the sim-to-real transfer arena)" if e == "env4" else ""),
                          config=dict(env=e)) for e in ("env2", "env3", "env4", "env5")},
}

# The studies -> the experiments each compares (env1's priors run is "priors_reward").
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


def experiment(name: str, preset: str = "default", **overrides) -> tuple[C.TrainConfig, dict[str, Any]]:
    """The named experiment on `preset` -> (TrainConfig, hyperparameters), through ``config.build``.

    ``overrides`` go by name to TrainConfig fields, env options or hyperparameters, e.g.
    ``experiment("two_targets", "tiny", num_seeds=1, n_beams=20, lr_q=3e-4)``, over the
    experiment's own; env options update the preset's ``env_overrides``.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; use one of {', '.join(EXPERIMENTS)}.")
    spec = EXPERIMENTS[name]
    try:
        fields, env_options, hyper = C.split_options(overrides)
    except ValueError as e:
        raise ValueError(f"{str(e).rstrip('.')} (experiment {name!r}).") from None
    return C.build(preset, set={**spec.get("config", {}), **fields}, env_set={**spec.get("env", {}), **env_options},
                   hyper={**spec.get("hypers", {}), **hyper})
