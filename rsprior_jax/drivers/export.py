"""Export one trained run's State-Net + Q-Net to a portable policy file (format: ``rsprior_jax.policy``).

>>> from rsprior_jax.drivers import export
>>> export.export("runs/env4/20250101-120000", "env4_policy.npz", seed_index=0)

or ``python -m rsprior_jax export RUN_DIR OUT_FILE [--seed-index I]``.
"""

from __future__ import annotations

import dataclasses
import os

import flax
import jax
import numpy as np

from rsprior_jax import policy, rundir
from rsprior_jax.config import TrainConfig
from rsprior_jax.envs import NavEnv
from rsprior_jax.sim import sensors


def policy_config(config: TrainConfig, env: NavEnv) -> dict:
    """What ``policy.Policy`` needs to rebuild the networks and check its inputs, plus context for people."""
    spec = env.observation_spec()
    return {
        "representation": config.representation, "modality": config.modality, "state_dim": config.state_dim,
        "hidden": config.hidden, "q_hidden": list(config.q_hidden), "num_actions": env.num_actions,
        "num_targets": env.num_targets, "targets": np.asarray(env.spec.targets).tolist(),
        "camera_shape": list(spec["camera"].shape), "n_beams": spec["lidar"].shape[0],
        "lidar_min_range": sensors.LIDAR_MIN_RANGE, "lidar_max_range": sensors.LIDAR_MAX_RANGE,
        "action_table": [list(a) for a in env.config.action_table], "control_period": float(env.control_period),
        "env": config.env, "env_config": dataclasses.asdict(env.config), "train_config": dataclasses.asdict(config),
    }


def _check_seed_index(seed_index, num_seeds):
    if not (isinstance(seed_index, int) and 0 <= seed_index < num_seeds):
        raise ValueError(f"seed index {seed_index!r} is invalid; the run has seeds 0 ... {num_seeds - 1}.")


def export_run(trainer, runs, seed_index: int, out_file: str, **provenance) -> dict:
    """Write run ``seed_index`` of ``runs`` (leading run axis) to ``out_file``; returns the stored config."""
    config = trainer.config
    _check_seed_index(seed_index, config.num_seeds)
    one = jax.tree_util.tree_map(lambda x: np.asarray(x[seed_index]), (runs.s_params, runs.q_params, runs.episodes))
    s_params, q_params, episodes = one
    # The State-Net's own variables only: no autoencoder decoder, and none for the true-pose baseline.
    s_params = {} if config.representation == "true_pose" else {"params": s_params["params"]}
    meta = {**policy_config(config, trainer.env), "seed_index": seed_index, "episodes_trained": int(episodes),
            "versions": {"jax": jax.__version__, "flax": flax.__version__}, **provenance}
    parent = os.path.dirname(os.path.abspath(out_file))
    try:
        os.makedirs(parent, exist_ok=True)
        policy.save(out_file, meta, s_params, q_params)
    except OSError as e:
        raise ValueError(f"cannot write the policy file {out_file!r}: {e.strerror or e}.") from None
    return meta


def export(run_dir: str, out_file: str, seed_index: int = 0) -> dict:
    """Restore run folder ``run_dir`` (its latest checkpoint) and write seed ``seed_index``'s policy to ``out_file``."""
    if not os.path.isfile(os.path.join(run_dir, "config.json")):
        raise ValueError(f"{run_dir!r} is not a run folder: it holds no config.json.")
    num_seeds = rundir.load_config(run_dir)[0].num_seeds
    _check_seed_index(seed_index, num_seeds)
    trainer, runs, _, hypers, seed = rundir.load_run(run_dir)
    return export_run(trainer, runs, seed_index, out_file, source_run=os.path.abspath(run_dir), seed=seed,
                      hypers=hypers)
