"""A run's settings from text: a preset, NAME=VALUE overrides, env options and hyperparameters -> (TrainConfig,
hyperparameters), checked before anything compiles. ``build`` is the one assembly, for every command line and the
studies' catalogue (``rsprior_jax.drivers.experiments``); ``parse_value`` and ``parse_pairs`` read one value and a
list of ``name=value`` options."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from rsprior_jax.config import DEFAULT_HYPERS, PRESETS, TrainConfig, preset, preset_hypers
from rsprior_jax.envs import EnvConfig, arena_path, env_config

_KINDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def parse_value(what: str, name: str, value, default):
    """`value` of setting `name` (``what``: "config field", "env option" or "hyperparameter") in the type of `default`.

    Text is parsed by that type: bool ``true``/``false``/``1``/``0``, int, float, a tuple of
    ints as ``64,64`` (of pairs as ``0.26,0;0.06,-1.2``), str; other values must already have
    it. A bad value raises ValueError, one sentence naming the setting and the type it needs.
    """
    kind = type(default)
    if kind is tuple:
        inner = type(default[0]) if default else int
        try:
            if inner is tuple:
                groups = value.split(";") if isinstance(value, str) else value
                item_kind, width = type(default[0][0]), len(default[0])
                out = tuple(
                    tuple(_parse_scalar(x, item_kind) for x in (g.split(",") if isinstance(g, str) else g))
                    for g in groups
                )
                if any(len(g) != width for g in out):
                    raise ValueError
                return out
            items = value.split(",") if isinstance(value, str) else value
            return tuple(_parse_scalar(x.strip() if isinstance(x, str) else x, inner) for x in items)
        except (TypeError, ValueError):
            expected = "pairs of numbers like 0.26,0;0.06,-1.2" if inner is tuple else "integers like 64,64"
            raise ValueError(f"{what} {name}={value!r} is invalid; it must be {expected}.") from None
    try:
        return _parse_scalar(value, kind)
    except (TypeError, ValueError):
        raise ValueError(f"{what} {name}={value!r} is invalid; it must be {_KINDS.get(kind, kind.__name__)}.") from None


def _parse_scalar(value, kind):
    if isinstance(value, str):
        text = value.strip()
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "1")
        return kind(text) if kind in (int, float) else text
    if kind is bool and isinstance(value, bool):
        return value
    if kind is int and isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    if kind is float and isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return float(value)
    if kind is str and isinstance(value, str):
        return value
    raise TypeError


def parse_pairs(items, flag: str) -> dict:
    """``["name=value", ...]`` (the CLI's ``--set`` / ``--env-set`` / ``--hyper``) -> {name: text}."""
    out = {}
    for item in items or ():
        name, sep, value = str(item).partition("=")
        if not sep or not name.strip():
            raise ValueError(f"{flag} option {item!r} must look like name=value.")
        out[name.strip()] = value.strip()
    return out


def _options(items, flag: str) -> dict:
    if items is None:
        return {}
    return dict(items) if isinstance(items, dict) else parse_pairs(items, flag)


_CONFIG_FIELDS = {f.name: f.default for f in dataclasses.fields(TrainConfig) if f.name != "env_overrides"}
_ENV_FIELDS = {f.name: f.default for f in dataclasses.fields(EnvConfig)}


def split_options(options: dict) -> tuple[dict, dict, dict]:
    """Options by name -> (TrainConfig fields, env options, hyperparameters); an unknown name raises ValueError."""
    unknown = sorted(set(options) - set(_CONFIG_FIELDS) - set(_ENV_FIELDS) - set(DEFAULT_HYPERS))
    if unknown:
        raise ValueError(
            f"unknown option(s) {', '.join(unknown)}; allowed: config fields "
            f"{', '.join(sorted(_CONFIG_FIELDS))}; env options {', '.join(sorted(_ENV_FIELDS))}; "
            f"hyperparameters {', '.join(DEFAULT_HYPERS)}."
        )
    pick = lambda names: {k: v for k, v in options.items() if k in names}
    return pick(_CONFIG_FIELDS), pick(_ENV_FIELDS), pick(DEFAULT_HYPERS)


def build(
    preset_name: str = "default", *, env: str | None = None, set=None, env_set=None, hyper=None
) -> tuple[TrainConfig, dict[str, Any]]:
    """The one assembly of a run's settings -> (validated TrainConfig, hyperparameters).

    ``set``, ``env_set`` and ``hyper`` are TrainConfig fields, env options and hyperparameters,
    each a dict or a list of ``"name=value"`` strings (the CLI's options); text values are
    parsed by the setting's type (``parse_value``). Env options update the preset's
    ``env_overrides`` and hyperparameters its ``PRESET_HYPERS``; ``env`` (an arena name or MJCF path)
    overrides ``set``'s. Everything is
    checked here, before anything compiles: a bad name or value raises ValueError.
    """
    if preset_name not in PRESETS:
        raise ValueError(f"unknown preset {preset_name!r}; use one of {', '.join(PRESETS)}.")
    fields = _options(set, "--set")
    if "env_overrides" in fields:
        raise ValueError("config field env_overrides is not set directly; give env options with --env-set (env_set).")
    unknown = sorted(k for k in fields if k not in _CONFIG_FIELDS)
    if unknown:
        raise ValueError(
            f"unknown config option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_CONFIG_FIELDS))}."
        )
    fields = {k: parse_value("config field", k, v, _CONFIG_FIELDS[k]) for k, v in fields.items()}
    if env is not None:
        fields["env"] = env
    arena_path(fields.get("env", PRESETS[preset_name].env))  # an unknown arena name fails here
    env_options = _options(env_set, "--env-set")
    unknown = sorted(k for k in env_options if k not in _ENV_FIELDS)
    if unknown:
        raise ValueError(f"unknown env option(s) {', '.join(unknown)}; allowed: {', '.join(sorted(_ENV_FIELDS))}.")
    env_over = {
        **dict(PRESETS[preset_name].env_overrides),
        **{k: parse_value("env option", k, v, _ENV_FIELDS[k]) for k, v in env_options.items()},
    }
    env_config(**env_over)  # bad env options fail here, with their own sentence
    cfg = preset(preset_name, **fields, env_overrides=tuple(sorted(env_over.items())))
    hyper = _options(hyper, "--hyper")
    return cfg, preset_hypers(
        preset_name,
        **{k: parse_value("hyperparameter", k, v, 0.0) if k in DEFAULT_HYPERS else v for k, v in hyper.items()},
    )
