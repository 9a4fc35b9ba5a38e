"""The State-Net update's E gradient steps at several widths (runs per vmapped program), with the minibatch's
observations and next observations through the State-Net apart (two passes of B) or joint (one pass of 2B;
``TrainConfig.pair_forward``), timed side by side in one process.

The runs are the default preset's (``--set`` changes fields), initialised from one seed, their replays filled
with random transitions (a gradient step's cost does not depend on the values: the default hyperparameters gate
no sort). Every (form, width) program is compiled first; then each timed round runs every program once, in an
order that alternates from round to round, so drift on a shared card spreads over all of them. The results of
the two forms are compared after one update of the widest group (max |difference| of the learned parameters:
float reassociation, not bits). The cached-state refresh of one run is timed too, and the State-Net's forward
pass of acting (every run's N observations, vmapped over the widest group's runs), each with the convolutions
of every ``--forward-impls`` form (``TrainConfig.forward_conv_impl``), the refresh also with its next states from
the continuing slots (``refresh_successors``; the random replay ends about 4% of its transitions). So is the rest of
one run's update after its gradient steps (``Trainer.after_update``: the probe set's states under the old and the new
parameters, their alignment, the TD probe before and after, the probe R^2), which the trainer computes per due run
in turn, beside the refresh.

    python experiments/pair_forward_widths.py --widths 1,2,4,8,16 --forward-impls lax,slices --json out.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax import priors
from rsprior_jax.drivers.measure import device_info, note
from rsprior_jax.networks import StateNet
from rsprior_jax.state_learning import vmap_over_runs
from rsprior_jax.train import init_args, make_train


def random_replay(replay, key):
    """`replay` [R, N, capacity, ...] with every leaf random and every slot written."""
    leaves, tree = jax.tree_util.tree_flatten(replay.data)
    keys = jax.random.split(key, len(leaves))

    def fill(x, k):
        if x.dtype == jnp.uint8:
            return jax.random.randint(k, x.shape, 0, 256, jnp.int32).astype(jnp.uint8)
        if x.dtype == jnp.bool_:
            return jax.random.bernoulli(k, 0.02, x.shape)
        if jnp.issubdtype(x.dtype, jnp.integer):
            return jax.random.randint(k, x.shape, 0, 3, x.dtype)
        return jax.random.uniform(k, x.shape, x.dtype, 0.0, 3.5)

    data = jax.tree_util.tree_unflatten(tree, [fill(x, k) for x, k in zip(leaves, keys)])
    capacity = leaves[0].shape[2]
    return replay.replace(data=data, count=jnp.full_like(replay.count, capacity), head=jnp.zeros_like(replay.head))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--widths", default="1,2,4,8,16")
    ap.add_argument("--forms", default="apart,joint")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--forward-impls", default="lax", help="forward_conv_impl forms of the refresh and acting timings")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", required=True)
    a = ap.parse_args()
    widths = [int(w) for w in a.widths.split(",")]
    forms = a.forms.split(",")
    base, _ = O.build("default", set={**O.parse_pairs(a.set, "--set"), "num_seeds": max(widths)})
    out = {"device": device_info(), "widths": widths, "forms": forms, "repeats": a.repeats,
           "state_update_steps": base.state_update_steps, "state_batch_size": base.state_batch_size,
           "conv_impl": base.conv_impl, "set": a.set, "programs": {}}
    trainers = {f: make_train(base.replace(pair_forward=f).validate()) for f in forms}
    runs = trainers[forms[0]].init(*init_args(base, C.hypers(), 0))
    replay = random_replay(runs.replay, jax.random.PRNGKey(1))
    args = (runs.s_params, runs.s_opt, replay, runs.key, runs.hypers)
    programs = {}
    for f in forms:
        t = trainers[f]
        fn = vmap_over_runs(t.state_update, t.state_update_gates)
        for g in widths:
            sub = jax.tree_util.tree_map(lambda x: x[:g], args)
            t0 = time.perf_counter()
            compiled = jax.jit(fn).lower(*sub).compile()
            compile_s = time.perf_counter() - t0
            for _ in range(2):  # warm-up
                jax.block_until_ready(compiled(*sub))
            programs[(f, g)] = (compiled, sub)
            out["programs"][f"{f}_{g}"] = {"form": f, "width": g, "compile_s": compile_s, "times_s": []}
            note(f"{f} width {g}: compiled in {compile_s:.1f} s")
    one = jax.tree_util.tree_map(lambda x: x[0], (runs.s_params, replay))
    impls = a.forward_impls.split(",")
    refresh, acting = {}, {}
    obs = jax.tree_util.tree_map(lambda x: x[:, :, 0], replay.data["obs"])  # [R, N, ...]: one observation per env
    for impl in impls:
        t = make_train(base.replace(forward_conv_impl=impl, refresh_successors=False).validate())  # the full refresh
        refresh[impl] = jax.jit(t.refresh_features).lower(*one).compile()
        succ = make_train(base.replace(forward_conv_impl=impl, refresh_successors=True).validate())
        refresh[f"{impl}_successors"] = jax.jit(succ.refresh_features).lower(*one).compile()
        net = StateNet(base.state_dim, base.modality, base.hidden, fusion=base.fusion,
                       lidar_hidden=base.lidar_hidden, conv_impl=impl)
        act_args = (runs.s_params, obs["camera"], obs["lidar"])
        acting[impl] = (jax.jit(jax.vmap(net.apply)).lower(*act_args).compile(), act_args)
        for _ in range(2):
            jax.block_until_ready(refresh[impl](*one))
            jax.block_until_ready(refresh[f"{impl}_successors"](*one))
            jax.block_until_ready(acting[impl][0](*acting[impl][1]))
        out[f"refresh_one_run_{impl}"] = {"times_s": []}
        out[f"refresh_one_run_{impl}_successors"] = {"times_s": []}
        out[f"acting_forward_{impl}"] = {"times_s": [], "runs": max(widths), "envs": base.num_envs}
    # the rest of one run's update, after its gradient steps (the old and the new params the same: its cost does
    # not depend on the values)
    tr = trainers[forms[0]]
    s0, rp0 = one
    q0, qt0, h0 = jax.tree_util.tree_map(lambda x: x[0], (runs.q_params, runs.q_target, runs.hypers))
    fractions = {k: jnp.zeros((), jnp.float32) for k in priors.FRACTIONS}
    after_args = (s0, s0, fractions, q0, qt0, rp0, h0, tr.probe_arrays())
    after = jax.jit(tr.after_update).lower(*after_args).compile()
    for _ in range(2):
        jax.block_until_ready(after(*after_args))
    out["after_update_one_run"] = {"times_s": []}
    order = list(programs)
    for r in range(a.repeats):
        for key in order if r % 2 == 0 else order[::-1]:
            compiled, sub = programs[key]
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*sub))
            out["programs"][f"{key[0]}_{key[1]}"]["times_s"].append(time.perf_counter() - t0)
        for impl in impls if r % 2 == 0 else impls[::-1]:
            for form in (impl, f"{impl}_successors"):
                t0 = time.perf_counter()
                jax.block_until_ready(refresh[form](*one))
                out[f"refresh_one_run_{form}"]["times_s"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            jax.block_until_ready(acting[impl][0](*acting[impl][1]))
            out[f"acting_forward_{impl}"]["times_s"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        jax.block_until_ready(after(*after_args))
        out["after_update_one_run"]["times_s"].append(time.perf_counter() - t0)
    timed = [*out["programs"].values()] + [v for k, v in out.items()
                                           if k.startswith(("refresh_", "acting_", "after_update_"))]
    for p in timed:
        p["median_s"] = statistics.median(p["times_s"])
    E = base.state_update_steps
    for p in out["programs"].values():
        p["ms_per_step"] = 1e3 * p["median_s"] / E
        p["ms_per_run_step"] = p["ms_per_step"] / p["width"]
        if "apart" in forms and p["form"] != "apart":
            p["over_apart"] = p["median_s"] / out["programs"][f"apart_{p['width']}"]["median_s"]
    if len(forms) > 1:  # the two forms' updates of the widest group, compared
        g = max(widths)
        res = {f: programs[(f, g)][0](*programs[(f, g)][1]) for f in forms}
        la, lb = (jax.tree_util.tree_leaves(res[f][0]) for f in forms[:2])
        paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(res[forms[0]][0])]
        out["param_diff_by_leaf"] = {k: float(jnp.max(jnp.abs(x - y))) for k, x, y in zip(paths, la, lb)}
        out["max_abs_param_diff"] = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(la, lb))
        out["bit_identical"] = all(bool(np.array_equal(np.asarray(x), np.asarray(y))) for x, y in zip(la, lb))
    with open(a.json, "w") as fh:
        json.dump(out, fh, indent=1)
    for k, p in out["programs"].items():
        print(f"{k:>10}: {p['median_s']:.4f} s, {p['ms_per_step']:.3f} ms/step, {p['ms_per_run_step']:.3f} ms/run-step"
              + (f", {p['over_apart']:.3f}x apart" if "over_apart" in p else "") + f", compile {p['compile_s']:.1f} s")
    for impl in impls:
        print(f"{impl}: refresh of one run {out[f'refresh_one_run_{impl}']['median_s']:.4f} s "
              f"({out[f'refresh_one_run_{impl}_successors']['median_s']:.4f} s from successors), acting's forward of "
              f"{max(widths)} runs {1e3 * out[f'acting_forward_{impl}']['median_s']:.3f} ms")
    print(f"the rest of one run's update (after_update): {1e3 * out['after_update_one_run']['median_s']:.3f} ms")
    if "max_abs_param_diff" in out:
        print(f"params after one update, width {max(widths)}: max |diff| {out['max_abs_param_diff']:.3e}, "
              f"bit identical {out['bit_identical']}")


if __name__ == "__main__":
    main()
