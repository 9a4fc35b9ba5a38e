"""The State-Net update benchmark (``bench --sections state_update``; bench.py's module doc): one update
event timed apart, then the same short training under each ``state_update_mode``, side by side."""

from __future__ import annotations

import hashlib
import statistics
import time

import jax
import numpy as np

from rsprior_jax import config as C
from rsprior_jax.drivers.loop import UpdateTimeline, budget_reached, run_chunks
from rsprior_jax.drivers.measure import WARMUP_RUNS, budget_env_steps, device_info, note, spread, timed_call
from rsprior_jax.schedule import chunk_limit
from rsprior_jax.state_learning import vmap_over_runs
from rsprior_jax.train import init_args, make_train


def tree_digest(tree) -> str:
    """SHA-256 of a pytree's leaves (their shapes, dtypes and bytes, in flattening order): equal digests, bit for
    bit the same values. The trainings' digests of the learned parameters tell whether repeats of one seed computed
    the same run (the GPU's reductions need not be deterministic)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(tree):
        a = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def repeats_bit_identical(trainings) -> bool | None:
    """Whether the trainings (repeats of one seed) learned the same parameters bit for bit; None for one training,
    which has no repeat to compare."""
    return len({t["params_sha256"] for t in trainings}) == 1 if len(trainings) > 1 else None


def check_state_update(config):
    if config.representation not in C.STATE_UPDATED:
        raise ValueError(f"the state_update section needs a State-Net with its own updates "
                         f"({', '.join(C.STATE_UPDATED)}); representation={config.representation!r} has none.")


def bench_state_update(config, seed: int = 0, repeats: int = 5, episodes: int | None = None,
                       on_part=None, modes=C.STATE_UPDATE_MODES, parts: bool = True) -> dict:
    """One State-Net update event of the preset, its parts timed apart (see the module doc; ``parts=False``: not
    measured, nor the training to the first update they need), then the trainings of `modes` in that order.
    ``on_part(res)``, if given, gets the result so far after the parts and after each mode's training.
    ``speedup_vs_map`` is given where "map" is among the modes."""
    check_state_update(config)
    R = config.num_seeds
    res = {"num_runs": R, "state_update_steps": config.state_update_steps, "state_batch_size": config.state_batch_size,
           "replay_transitions": config.num_envs * config.buffer_capacity,
           "refresh_batch_size": config.refresh_batch_size, "parts": parts}
    if parts:
        res.update(_event_parts(config, seed, repeats))
    res["device"] = device_info()
    report_part = on_part or (lambda _res: None)
    report_part(dict(res, modes={}))
    res["modes"] = bench_state_update_modes(config, seed=seed, repeats=min(repeats, 3), episodes=episodes,
                                            modes=modes, on_mode=lambda done: report_part(dict(res, modes=done)))
    if "map" in res["modes"]:
        base = res["modes"]["map"]["amortised_env_steps_per_s"]["median"]
        for m in res["modes"].values():
            m["speedup_vs_map"] = m["amortised_env_steps_per_s"]["median"] / base
    return res


def _event_parts(config, seed: int, repeats: int) -> dict:
    """The runs trained to their first State-Net update, then one update event's parts, each timed apart."""
    trainer = make_train(config)
    runs = trainer.init(*init_args(config, C.hypers(), seed))
    first_update = lambda runs: int(np.asarray(runs.state_updates).min()) >= 1
    trained = run_chunks(trainer.chunk, runs, signals=False, done=first_update,
                         limit=chunk_limit(config, trainer.env.config.max_steps))
    runs, chunks = trained.runs, trained.chunk
    note(f"state_update: every run past its first update after {chunks} chunks")
    args = (runs.s_params, runs.s_opt, runs.replay, runs.key, runs.hypers)
    first = jax.tree_util.tree_map(lambda x: x[0], args)
    one = trainer.state_update
    res = {"chunks_before": chunks, "first_update_reached": first_update(runs)}
    # "at_once" as the trainer's vmapped updates compute it; "at_once_batched_gates" as they did before the gates
    # were unbatched (each run's own gates under the vmap: both sides of each gated part computed for every run).
    parts = [("one_run", one, first), ("in_turn", lambda *a: jax.lax.map(lambda t: one(*t), a), args),
             ("at_once", vmap_over_runs(one, trainer.state_update_gates), args),
             ("at_once_batched_gates", jax.vmap(one), args)]
    if config.cache_features:
        parts.append(("refresh", trainer.refresh_features, (first[0], first[2])))
    for name, fn, fn_args in parts:
        res[name] = timed_call(fn, *fn_args, repeats=repeats)
        note(f"state_update: {name} compiled in {res[name]['compile_s']:.1f} s, median {res[name]['median_s']:.3f} s")
    res["at_once_over_in_turn"] = res["at_once"]["median_s"] / res["in_turn"]["median_s"]
    res["batched_gates_over_at_once"] = res["at_once_batched_gates"]["median_s"] / res["at_once"]["median_s"]
    return res  # the replays of R runs are freed on return, before the trainings


def bench_state_update_modes(config, seed: int = 0, repeats: int = 3, episodes: int | None = None,
                             modes=C.STATE_UPDATE_MODES, warmup_chunks: int = WARMUP_RUNS, on_mode=None) -> dict:
    """The same short training under each ``state_update_mode``, side by side (see the module doc).
    ``on_mode(out)``, if given, gets the modes measured so far after each one."""
    if episodes is None:  # through the schedule's first two State-Net updates
        episodes = min(config.episodes, config.random_episodes + 2 * config.state_update_every)
    out = {}
    for mode in modes:
        cfg = config.replace(state_update_mode=mode, episodes=episodes).validate()
        trainer = make_train(cfg)
        init = lambda: trainer.init(*init_args(cfg, C.hypers(), seed))
        t0 = time.perf_counter()
        compiled = trainer.chunk.lower(init()).compile()
        compile_s = time.perf_counter() - t0
        note(f"state_update: {mode} training chunk compiled in {compile_s:.1f} s")
        runs = init()
        for _ in range(warmup_chunks):
            runs = jax.block_until_ready(compiled(runs)[0])
        note(f"state_update: {mode}: {warmup_chunks} warm-up chunks done")
        trainings = []
        for repeat in range(repeats):
            runs = jax.block_until_ready(init())
            timeline = UpdateTimeline(runs.state_updates)  # (seconds, State-Net updates in the chunk)
            runs = run_chunks(compiled, runs, timeline, signals=False, done=budget_reached(cfg.episodes),
                              limit=chunk_limit(cfg, trainer.env.config.max_steps)).runs
            chunks = timeline.chunks
            env_steps = int(np.asarray(runs.env_steps).sum()) * cfg.num_envs
            in_budget = budget_env_steps(runs, cfg.episodes, cfg.num_envs)
            total = sum(t for t, _ in chunks)
            with_update = [t for t, n in chunks if n]
            without = [t for t, n in chunks if not n]
            trainings.append({
                "chunks": len(chunks), "chunk_s_total": total, "env_steps": env_steps,
                "lockstep_env_slots": len(chunks) * cfg.chunk_steps * cfg.num_envs * cfg.num_seeds,
                "amortised_env_steps_per_s": env_steps / total,
                "budget_env_steps": in_budget, "budget_env_steps_per_s": in_budget / total,
                "chunks_with_update": len(with_update), "updates_per_chunk_with_update": [n for _, n in chunks if n],
                "chunk_with_update_median_s": statistics.median(with_update) if with_update else None,
                "chunk_without_update_median_s": statistics.median(without) if without else None,
                "episodes": np.asarray(runs.episodes).tolist(),
                "state_updates": np.asarray(runs.state_updates).tolist(),
                "run_env_steps": np.asarray(runs.env_steps).tolist(),
                "params_sha256": tree_digest((runs.s_params, runs.q_params))})
            note(f"state_update: {mode}: training {repeat + 1}/{repeats}, {len(chunks)} chunks in {total:.1f} s")
        out[mode] = {"state_update_mode": mode, "num_runs": cfg.num_seeds, "num_envs": cfg.num_envs,
                     "episodes": episodes, "chunk_steps": cfg.chunk_steps, "conv_impl": cfg.conv_impl,
                     "coalesce_wait_steps": cfg.coalesce_wait_steps if mode == "coalesce" else None,
                     "coalesce_group": cfg.coalesce_group if mode == "coalesce" else None,
                     "compile_s": compile_s, "warmup_chunks": warmup_chunks,
                     "amortised_env_steps_per_s": spread([t["amortised_env_steps_per_s"] for t in trainings]),
                     "budget_env_steps_per_s": spread([t["budget_env_steps_per_s"] for t in trainings]),
                     "repeats_bit_identical": repeats_bit_identical(trainings),
                     "trainings": trainings}
        if on_mode:
            on_mode(dict(out))
    return out
