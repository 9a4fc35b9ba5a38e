"""A fixed probe set of observations per arena, and a ridge probe of what a state encodes.

``probe_dataset(env)`` explores the arena with uniformly random actions from a key that does not
depend on any run's seed, so every run, seed and representation of one arena (and env config) is
scored on the same observations: a probe score compares representations, where a score on each
policy's own rollouts would not. ``ridge_probe_r2`` fits a linear read-out (closed-form ridge) of
ground-truth quantities from the states on one part of the set and scores R^2 on the rest.
"""

from __future__ import annotations

import contextlib
import math

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import exports
from rsprior_jax.keys import host_keys

# Ground truth of each probe observation, the columns of ``truth``.
TARGETS = ("x", "y", "cos", "sin", "distance", "heading")
PROBE_SEED = 20200110  # fixed: the probe set is a constant of the arena, not of a run
PROBE_ENVS = 64  # random walks explored side by side
PROBE_STRIDE = 16  # env steps between two kept observations of one walk (less correlated samples)
RIDGE_LAMBDA = 1.0  # on standardised states (``standardised_r2``); small beside the fit's ~500 samples

_CACHE: dict = {}


def probe_dataset(env, n: int = 1024, key=None) -> dict:
    """``n`` observations of ``env`` from random exploration, in a fixed shuffled order.

    ``PROBE_ENVS`` envs start from ``env.reset`` and take uniformly random actions (auto-resetting
    after a crash, the target or the step limit) for ``ceil(n / PROBE_ENVS) * PROBE_STRIDE`` steps;
    every ``PROBE_STRIDE``-th observation is kept, and the first ``n`` of a fixed permutation are
    returned. Deterministic: ``key`` defaults to ``PRNGKey(PROBE_SEED)``, and the result is cached per
    (arena, env config, n, key) in this process, and on disk beside the kept programs (``exports.kept_arrays``: keyed
    also by this package's source, the libraries and the devices), so a warm start does not explore again.

    Returns NumPy arrays: ``camera`` [n, H, W, 3] uint8, ``lidar`` [n, n_beams] float32, ``target``
    [n, 2], ``pose`` [n, 3] (x, y, yaw) and ``truth`` [n, 6] float32 with the columns of ``TARGETS``
    (x, y, cos yaw, sin yaw, distance to the target, heading error to it).
    """
    # The set is a constant, never a traced value: first asked for inside a trace, it is evaluated now, op by op
    # (``ensure_compile_time_eval``, ~100 small compiles); outside one, as one jitted program.
    # The default key is made on the host (``host_keys``), and whether this is a trace is asked only when the set is
    # explored: a warm start, which reads the set from disk, runs no program on the device for either.
    with jax.ensure_compile_time_eval():
        key = host_keys(lambda: jax.random.PRNGKey(PROBE_SEED)) if key is None else key
        raw = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
        cache_key = (env.name, env.config, np.asarray(env.spec.targets).tobytes(), int(n), np.asarray(raw).tobytes())
    if cache_key not in _CACHE:
        def explored():
            in_trace = isinstance(jnp.zeros(()) + 0, jax.core.Tracer)
            with jax.ensure_compile_time_eval() if in_trace else contextlib.nullcontext():
                return _explore(env, int(n), key)

        identity = (exports.model_bytes(env.spec.model), repr(env.config), *cache_key[2:])
        _CACHE[cache_key] = exports.kept_arrays("probe", identity, explored)
    return _CACHE[cache_key]


def probe_shapes(env, n: int = 1024) -> dict:
    """The shapes and dtypes (``jax.ShapeDtypeStruct``) of ``probe_dataset(env, n)``'s arrays, without exploring."""
    spec = env.observation_spec()
    f32 = lambda *shape: jax.ShapeDtypeStruct((int(n), *shape), np.float32)
    return {"camera": jax.ShapeDtypeStruct((int(n), *spec["camera"].shape), np.uint8),
            "lidar": f32(*spec["lidar"].shape), "target": f32(2), "pose": f32(3), "truth": f32(len(TARGETS))}


def _explore(env, n, key):
    if n < 1:
        raise ValueError(f"the probe set needs at least 1 observation, got n={n}.")
    walks = min(PROBE_ENVS, n)
    kept = math.ceil(n / walks)

    @jax.jit
    def explore(key):  # one program: the keys, the walks, the shuffle and its gathers (no eager op compiles)
        k_reset, k_act, k_perm = jax.random.split(key, 3)
        states = jax.vmap(env.reset)(jax.random.split(k_reset, walks))

        def record(es):
            pose = es.info["pose"]
            truth = jnp.stack([pose[:, 0], pose[:, 1], jnp.cos(pose[:, 2]), jnp.sin(pose[:, 2]),
                               es.info["distance"], es.info["heading_error"]], -1)
            return dict(camera=es.obs["camera"], lidar=es.obs["lidar"], target=es.target, pose=pose, truth=truth)

        def walk(es, k):
            def one(es, k):
                actions = jax.random.randint(k, (walks,), 0, env.num_actions)
                return env.step_batch(es, actions), None

            es, _ = jax.lax.scan(one, es, jax.random.split(k, PROBE_STRIDE))
            return es, record(es)

        _, out = jax.lax.scan(walk, states, jax.random.split(k_act, kept))
        order = jax.random.permutation(k_perm, kept * walks)[:n]
        return jax.tree_util.tree_map(lambda x: x.reshape(-1, *x.shape[2:])[order], out)  # [n, ...]

    out = explore(key)
    return {k: np.asarray(v).astype(np.float32 if k != "camera" else np.uint8) for k, v in out.items()}


def ridge_probe_r2(states, targets, lam, split):
    """R^2 per target of a ridge regression from states, fitted on rows ``[:split]``, scored on ``[split:]``.

    states: [P, n]; targets: [P, T]; lam: the ridge penalty on the coefficients (the intercept is not
    penalised, as ``sklearn.linear_model.Ridge(alpha=lam)``); split: static int. R^2 = 1 - SS_res /
    SS_tot on the held-out rows, SS_tot about their own mean (``sklearn.metrics.r2_score``); 1 is a
    perfect read-out, 0 no better than the held-out mean, below 0 worse. Returns [T] float32.
    """
    x = jnp.asarray(states, jnp.float32)
    y = jnp.asarray(targets, jnp.float32)
    mm = lambda a, b: jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST)
    x_fit, y_fit, x_test, y_test = x[:split], y[:split], x[split:], y[split:]
    mx, my = x_fit.mean(0), y_fit.mean(0)
    xc = x_fit - mx
    gram = mm(xc.T, xc) + lam * jnp.eye(x.shape[1], dtype=jnp.float32)
    coef = jnp.linalg.solve(gram, mm(xc.T, y_fit - my))  # [n, T]
    pred = mm(x_test - mx, coef) + my
    ss_res = jnp.sum(jnp.square(y_test - pred), 0)
    ss_tot = jnp.sum(jnp.square(y_test - y_test.mean(0)), 0)
    return 1.0 - ss_res / jnp.maximum(ss_tot, 1e-12)


def standardised_r2(states, targets, split, lam=RIDGE_LAMBDA):
    """``ridge_probe_r2`` on states standardised per dimension by the fit rows' mean and std.

    The penalty then means the same whatever the states' scale, so representations (and the same
    State-Net before and after an update) are comparable. A constant dimension stays 0.
    """
    x = jnp.asarray(states, jnp.float32)
    fit = x[:split]
    std = fit.std(0)
    x = (x - fit.mean(0)) / jnp.where(std > 1e-8, std, 1.0)
    return ridge_probe_r2(x, targets, lam, split)
