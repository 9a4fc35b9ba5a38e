"""config.build: one assembly of preset, NAME=VALUE overrides and env options, typed and checked."""

import pytest

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.drivers import experiments as X


def test_text_values_are_parsed_by_the_fields_type():
    cfg, hyp = O.build("tiny", env="env3", set=["q_hidden=32,16", "cache_features=false", "state_dim=3",
                                               "conv_impl=lax"],
                       env_set=["n_beams=20", "lidar_noise_std=0.1", "reward=orientation",
                                "action_table=0.2,0;0.05,-1;0.05,1"],
                       hyper=["lr_q=3e-4", "w_causality=5"])
    assert (cfg.env, cfg.q_hidden, cfg.cache_features, cfg.state_dim, cfg.conv_impl) == \
        ("env3", (32, 16), False, 3, "lax")
    env = dict(cfg.env_overrides)
    assert env["n_beams"] == 20 and env["max_steps"] == 60  # the preset's own env options stay
    assert env["lidar_noise_std"] == 0.1 and env["reward"] == "orientation"
    assert env["action_table"] == ((0.2, 0.0), (0.05, -1.0), (0.05, 1.0))
    assert float(hyp["lr_q"]) == pytest.approx(3e-4) and float(hyp["w_causality"]) == 5.0


def test_dicts_and_text_give_the_same_config():
    text = O.build("tiny", set=["episodes=7", "cache_features=1"], env_set=["max_steps=40"], hyper=["eps=0.2"])
    typed = O.build("tiny", set={"episodes": 7, "cache_features": True}, env_set={"max_steps": 40},
                    hyper={"eps": 0.2})
    assert text[0] == typed[0] and float(text[1]["eps"]) == float(typed[1]["eps"])
    assert O.build("tiny")[0] == C.preset("tiny").replace(env_overrides=tuple(sorted(C.PRESETS["tiny"].env_overrides)))


@pytest.mark.parametrize("kw, message", [
    (dict(set=["cache_features=maybe"]), "config field cache_features='maybe' is invalid; it must be true or false."),
    (dict(set=["state_dim=2.5"]), "config field state_dim='2.5' is invalid; it must be an integer."),
    (dict(set=["q_hidden=64,x"]), "config field q_hidden='64,x' is invalid; it must be integers like 64,64."),
    (dict(set={"episodes": True}), "config field episodes=True is invalid; it must be an integer."),
    (dict(env_set=["n_beams=many"]), "env option n_beams='many' is invalid; it must be an integer."),
    (dict(env_set=["action_table=1,2;3"]), "env option action_table='1,2;3' is invalid; it must be pairs"),
    (dict(hyper=["lr_q=inf"]), "hyperparameter lr_q=inf is invalid; it must be a finite number >= 0."),
    (dict(hyper=["gamma=nan"]), "hyperparameter gamma=nan is invalid"),
    (dict(hyper=["lr_q=fast"]), "hyperparameter lr_q='fast' is invalid; it must be a number."),
    (dict(set=["bogus=1"]), "unknown config option(s) bogus"),
    (dict(env_set=["bogus=1"]), "unknown env option(s) bogus"),
    (dict(hyper=["bogus=1"]), "unknown hyperparameter(s) bogus"),
    (dict(set=["state_dim"]), "--set option 'state_dim' must look like name=value."),
    (dict(set=["env_overrides=x"]), "env_overrides is not set directly"),
    (dict(env="env9"), "unknown env 'env9'"),
    (dict(set=["state_dim=0"]), "config state_dim=0 is invalid"),
    (dict(set=["coalesce_group=-1"]), "config coalesce_group=-1 is invalid; it must be a non-negative integer."),
    (dict(set=["coalesce_wait_steps=-2"]), "config coalesce_wait_steps=-2 is invalid"),
    (dict(set=["pair_forward=both"]), "config pair_forward='both' is invalid; use one of ('apart', 'joint')."),
])
def test_bad_values_are_one_sentence(kw, message):
    with pytest.raises(ValueError) as e:
        O.build("tiny", **kw)
    assert message in str(e.value) and str(e.value).count(". ") == 0


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        O.build("huge")


def test_hypers_refuse_non_finite_values():
    for bad in (float("inf"), float("nan")):
        with pytest.raises(ValueError, match="finite"):
            C.hypers(lr_q=bad)


def test_experiment_layers_preset_experiment_and_overrides():
    cfg, hyp = X.experiment("reward_orientation", "tiny", num_seeds=1, n_beams=20, lr_q=3e-4, q_hidden="8,8")
    assert cfg.num_seeds == 1 and cfg.q_hidden == (8, 8)
    assert dict(cfg.env_overrides) == {"n_beams": 20, "max_steps": 60, "reward": "orientation"}
    assert float(hyp["lr_q"]) == pytest.approx(3e-4)
    with pytest.raises(ValueError, match="unknown option.*bogus.*experiment 'true_pose'"):
        X.experiment("true_pose", "tiny", bogus=1)


def test_a_wide_group_no_wider_than_the_group_is_none():
    """coalesce_wide_group (16 by default) at or below coalesce_group means every group is coalesce_group wide: a
    larger group alone is a valid setting, not an error."""
    assert O.build("default", set=["coalesce_group=16"])[0].coalesce_wide_group == 16
    assert O.build("default", set=["coalesce_group=32"])[0].coalesce_group == 32
