"""The paper's studies as named runs: ``EXPERIMENTS``, ``STUDIES`` and ``experiment(name, preset)``.

Each experiment is what it is (``about``) and its overrides of TrainConfig fields
(``config``), env options (``env``) and hyperparameters (``hypers``) on top of a preset; a
study compares some of them. ``CLAIMS`` are the paper's claims the studies test, each with
its measured quantity, claimed side and threshold (fixed before the numbers). Only the
reproduction and its report read this catalogue.
"""

from __future__ import annotations

from typing import Any

from rsprior_jax import config as C
from rsprior_jax import options as O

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
    """The named experiment on `preset` -> (TrainConfig, hyperparameters), through ``options.build``.

    ``overrides`` go by name to TrainConfig fields, env options or hyperparameters, e.g.
    ``experiment("two_targets", "tiny", num_seeds=1, n_beams=20, lr_q=3e-4)``, over the
    experiment's own; env options update the preset's ``env_overrides``.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; use one of {', '.join(EXPERIMENTS)}.")
    spec = EXPERIMENTS[name]
    try:
        fields, env_options, hyper = O.split_options(overrides)
    except ValueError as e:
        raise ValueError(f"{str(e).rstrip('.')} (experiment {name!r}).") from None
    return O.build(preset, set={**spec.get("config", {}), **fields}, env_set={**spec.get("env", {}), **env_options},
                   hyper={**spec.get("hypers", {}), **hyper})


# ---- the paper's claims that the studies test -------------------------------------------------
#
# Fixed before the numbers they judge (``drivers.claims`` evaluates them; the verdict rule is
# ``stats.VERDICT_RULE_MD``). Each row: the claim in words ({episodes}: the episode budget of
# arm a's run), the study whose runs it reads, arm a and (optionally) arm b as (field,
# experiment), the statistic over seeds, the claimed side ("above", "below", or "within": |a - b|
# < threshold) and the threshold. Fields: a key of eval.json with per-seed values (last_success,
# last_crash, return_auc, eval_success, ...), ``own_rollouts.X`` / ``probe_set.X`` (the analysis
# of each seed on its greedy rollouts / on the arena's fixed probe set: n_components, gtc_mean,
# knn_mse, target_separation) or ``robustness.X`` (the lights-off test, per seed). Two arms of
# one experiment are paired: the quantity is the per-seed difference. Crash fields count lower
# as better in P(a beats b).
#
# state_dim_5 is priors_reward's run (the same config). The target separation is partly built in: the
# two-target State-Net gets the target's (x, y) in its last layer.
#
# The first rows (to the lights-off rows) are RESULTS.md's claims table, thresholds included:
# written after the first 3-seed reproduction had been seen and fixed before the 10-seed one.
# The equality rows, the probe-set rows and "reaches the target after the lights return" were
# added, with their thresholds, before any 10-seed number.
CLAIMS: tuple[dict, ...] = (
    dict(claim="SRL+RL nears the true-pose agent within {episodes} episodes", study="baselines",
         a=("last_success", "priors_reward"), b=("last_success", "true_pose"), side="above", threshold=-0.1),
    dict(claim="End-to-end RL does not converge within {episodes} episodes", study="baselines",
         a=("last_success", "end_to_end"), b=("last_success", "true_pose"), side="below", threshold=-0.1),
    dict(claim="New priors lower the crash ratio against the original priors", study="priors",
         a=("last_crash", "priors_reward"), b=("last_crash", "priors_action"), side="below", threshold=0.0),
    dict(claim="... and its spread over seeds", study="priors", statistic="std",
         a=("last_crash", "priors_reward"), b=("last_crash", "priors_action"), side="below", threshold=0.0),
    dict(claim="Camera+LiDAR beats camera only", study="modalities",
         a=("last_success", "priors_reward"), b=("last_success", "modality_camera"), side="above", threshold=0.0),
    dict(claim="Camera+LiDAR beats LiDAR only", study="modalities",
         a=("last_success", "priors_reward"), b=("last_success", "modality_lidar"), side="above", threshold=0.0),
    dict(claim="n = 2 is too small (against n = 5)", study="state_dim",
         a=("last_success", "state_dim_2"), b=("last_success", "state_dim_5"), side="below", threshold=0.0),
    dict(claim="n = 3 is too small (against n = 5)", study="state_dim",
         a=("last_success", "state_dim_3"), b=("last_success", "state_dim_5"), side="below", threshold=0.0),
    dict(claim="n = 100 learns slower (return AUC, against n = 5)", study="state_dim",
         a=("return_auc", "state_dim_100"), b=("return_auc", "state_dim_5"), side="below", threshold=0.0),
    dict(claim="An obstacle on the path adds a principal component (own rollouts)", study="arenas",
         a=("own_rollouts.n_components", "arena_env3"), b=("own_rollouts.n_components", "priors_reward"),
         side="above", threshold=0.5),
    dict(claim="The states separate by target (own rollouts)", study="multi_target",
         a=("own_rollouts.target_separation", "two_targets"), side="above", threshold=0.5),
    dict(claim="The agent does not crash while blind", study="robustness",
         a=("robustness.crash_while_dark", "priors_reward"), side="below", threshold=0.05),
    dict(claim="The dark interval costs less than 0.1 success (same starts, lights never off)", study="robustness",
         a=("robustness.success", "priors_reward"), b=("robustness.lights_on_success", "priors_reward"),
         side="above", threshold=-0.1),
    dict(claim="The agent reaches the target after the lights return (most episodes still running)",
         study="robustness", a=("robustness.success_after_lights_on", "priors_reward"), side="above", threshold=0.5),
    dict(claim="An obstacle on the path adds a principal component (probe set)", study="arenas",
         a=("probe_set.n_components", "arena_env3"), b=("probe_set.n_components", "priors_reward"),
         side="above", threshold=0.5),
    *(dict(claim=f"As many principal components in {env} as in env1 ({source.replace('_', ' ')})", study="arenas",
           a=(f"{source}.n_components", f"arena_{env}"), b=(f"{source}.n_components", "priors_reward"),
           side="within", threshold=0.5)
      for source in ("own_rollouts", "probe_set") for env in ("env2", "env4", "env5")),
    dict(claim="The states separate by target (probe set)", study="multi_target",
         a=("probe_set.target_separation", "two_targets"), side="above", threshold=0.5),
)
