"""The camera convolutions of the State-Net update under vmap over runs: the `slices` patches channel-major
(``[..., C, window]``, the patch convolution's order; the package's until 2026-12-22) against the window offsets
outside the channels (``[..., window, C]``, the kernel's own ``[*window, C, F]`` order; the package's since), side by
side.

Why: on one H100 (2026-12-22, BENCHMARKS.md, the section on group sizes) the 24-wide update's first-layer patches,
a concatenate whose minor axis is the 25 window offsets, took 4.6 s of an 8.7 s release. With the offsets outside
the channels each offset writes runs of C contiguous values instead of single ones. Both layouts multiply the same
patches by the same kernel, in another order of the sum (so not bit for bit the same numbers).

What is timed: for R runs with their own kernels (a ``vmap``), the gradient of a loss of both camera layers (conv1
5x5/2 from 3 to 16 channels, tanh, conv2 3x3/2 from 16 to 32) on a batch of B images of 24x32, compiled, two
warm-ups, then ``--repeats`` timed calls alternating between the layouts; also how far each layout's output is
from ``lax.conv_general_dilated`` (the reference both should match). Then the State-Net's pair of batches (obs and
next_obs, B images each, as in its loss): both through the camera in two passes (the package's) or in one pass of
2B images, for each layout, timed alike (``pairs``). Last, the first layer alone on uint8 pixels, as the package
normalises them, in five forms (``first_layer``, see ``first_layer``). Any device: the JSON names it.

Two more ways to build the same offset-major patches (the same values in the same layout, so the same matmul: bit
for bit the package's results): ``two_stage`` (two concatenates of 5 (or 3) strided slices each, the column offsets
then the row offsets, instead of one of 25 (or 9)), timed in both layers and in the first alone, and ``gather`` (one
gather at static indices, ``networks.gathered_patches``: the package's first layer since), in the first layer alone
(its transpose, a scatter-add, would be conv2's backward pass).

    python experiments/patch_layout_bench.py --runs 24 --batch 256 --out patch_layout.json
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from rsprior_jax.networks import gathered_patches, offset_slices, strided_patches  # noqa: E402

LAYERS = (((5, 5), (2, 2), 3, 16), ((3, 3), (2, 2), 16, 32))  # (window, strides, in, out): the camera branch's


def two_stage_patches(x, window, strides, padding):
    """The offset-major patches of ``strided_patches(..., offsets_minor=False)``, the same values in the same
    layout, built in two stages of strided slices: the column offsets first ([B, H', w, kw, C], from the padded
    rows), then the row offsets of that ([B, h, w, kh, kw, C]); two concatenates of kw and kh pieces instead of one of
    kh * kw."""
    (kh, kw), (sh, sw) = window, strides
    pads = jax.lax.padtype_to_pads(x.shape[1:3], window, strides, padding)
    x = jnp.pad(x, [(0, 0), *pads, (0, 0)])
    h = (x.shape[1] - kh) // sh + 1
    w = (x.shape[2] - kw) // sw + 1
    cols = jnp.stack([x[:, :, dx : dx + (w - 1) * sw + 1 : sw] for dx in range(kw)], -2)  # [B, H', w, kw, C]
    rows = jnp.stack([cols[:, dy : dy + (h - 1) * sh + 1 : sh] for dy in range(kh)], -3)  # [B, h, w, kh, kw, C]
    return rows.reshape(*rows.shape[:3], -1)


def conv(layout, x, kernel, window, strides):
    features = kernel.shape[-1]
    if layout == "two_stage":
        return two_stage_patches(x, window, strides, "SAME") @ kernel.reshape(-1, features)
    if layout == "channel_major":  # PatchConv(extract="slices") until 2026-12-22
        return strided_patches(x, window, strides, "SAME") @ jnp.moveaxis(kernel, -2, 0).reshape(-1, features)
    if layout == "offset_major":  # PatchConv(extract="slices") since
        return strided_patches(x, window, strides, "SAME", offsets_minor=False) @ kernel.reshape(-1, features)
    dims = ("NHWC", "HWIO", "NHWC")
    return jax.lax.conv_general_dilated(x, kernel, strides, "SAME", dimension_numbers=dims)


def camera(layout, kernels, images):
    h = images
    for (window, strides, _, _), k in zip(LAYERS, kernels):
        h = jnp.tanh(conv(layout, h, k, window, strides))
    return h


def timed(losses, args, repeats):
    """{name: compile_s, times_s, median_s} of each loss's gradient, vmapped over the runs: compiled, warmed up twice,
    then `repeats` timed calls, the losses alternating."""
    fns, out = {}, {}
    for name, loss in losses.items():
        t0 = time.perf_counter()
        fns[name] = jax.jit(jax.vmap(jax.grad(loss))).lower(*args).compile()
        out[name] = {"compile_s": time.perf_counter() - t0, "times_s": []}
        for _ in range(2):
            jax.block_until_ready(fns[name](*args))
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            out[name]["times_s"].append(time.perf_counter() - t0)
    for r in out.values():
        r["median_s"] = statistics.median(r["times_s"])
    return out


def pair_times(layouts, kernels, obs, next_obs, repeats):
    """{f"{layout}_{split|joint}": compile_s, median_s, times_s} of the gradient of a loss of both batches' camera
    features, the two batches through the camera one after the other (split) or concatenated (joint)."""

    def loss(layout, joint, ks, a, b):
        if joint:
            h = camera(layout, ks, jnp.concatenate([a, b]))
            return jnp.sum(h[: a.shape[0]] * h[a.shape[0] :])
        return jnp.sum(camera(layout, ks, a) * camera(layout, ks, b))

    losses = {f"{layout}_{'joint' if joint else 'split'}": functools.partial(loss, layout, joint)
              for layout in layouts for joint in (False, True)}
    return timed(losses, (kernels, obs, next_obs), repeats)


def first_layer(variant, kernel, pixels):
    """The camera's conv1 on uint8 `pixels` [B, 24, 32, 3] as the package normalises them (x / 255 - 0.5):
    "offset_major" (`slices` before its first layer was gathered: float patches @ kernel), "two_stage" and "gather"
    (the same patches built by ``two_stage_patches`` and ``networks.gathered_patches``), "centred_int16" (patches of
    the int16 2x - 255, exact in any float format of 8 or more mantissa bits, @ kernel, then / 510: half as many
    bytes of patches) or "shifted_sum" (the sum over the 25 window offsets of each strided slice @ that offset's [3, 16]
    kernel: no patch array)."""
    window, strides, _, features = LAYERS[0]
    if variant == "centred_int16":
        centred = 2 * pixels.astype(jnp.int16) - 255
        patches = strided_patches(centred, window, strides, "SAME", offsets_minor=False)
        return (patches.astype(jnp.float32) @ kernel.reshape(-1, features)) / 510.0
    x = pixels.astype(jnp.float32) / 255.0 - 0.5
    if variant in ("offset_major", "two_stage"):
        return conv(variant, x, kernel, window, strides)
    if variant == "gather":
        return gathered_patches(x, window, strides, "SAME") @ kernel.reshape(-1, features)
    if variant == "shifted_sum":
        per_offset = kernel.reshape(-1, x.shape[-1], features)  # [25, 3, 16], row-major offsets
        pieces = offset_slices(x, window, strides, "SAME")  # 25 of [B, h, w, 3]
        return sum(piece @ k for piece, k in zip(pieces, per_offset))
    return conv("lax", x, kernel, window, strides)


def first_layer_times(runs, batch, repeats):
    """{variant: compile_s, median_s, times_s, max_abs_diff_vs_lax} of the kernel gradient of a loss of conv1 on
    uint8 images, vmapped over `runs` runs with their own kernels, the variants timed alternately."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    pixels = jax.random.randint(k1, (runs, batch, 24, 32, 3), 0, 256).astype(jnp.uint8)
    window, _, c_in, c_out = LAYERS[0]
    kernel = 0.1 * jax.random.normal(k2, (runs, *window, c_in, c_out))
    variants = ("offset_major", "two_stage", "gather", "centred_int16", "shifted_sum")
    out = timed({v: (lambda k, x, v=v: jnp.sum(jnp.tanh(first_layer(v, k, x)) ** 2)) for v in variants},
                (kernel, pixels), repeats)
    reference = np.asarray(jax.jit(jax.vmap(functools.partial(first_layer, "lax")))(kernel, pixels))
    for v in variants:
        got = np.asarray(jax.jit(jax.vmap(functools.partial(first_layer, v)))(kernel, pixels))
        out[v]["max_abs_diff_vs_lax"] = float(np.max(np.abs(got - reference)))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=24)
    p.add_argument("--batch", type=int, default=256, help="images per run (the State-Net batch)")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--out", default=None, help="JSON file")
    args = p.parse_args(argv)
    if min(args.runs, args.batch, args.repeats) < 1:
        raise SystemExit("error: --runs, --batch and --repeats must be at least 1")
    keys = jax.random.split(jax.random.PRNGKey(0), 1 + len(LAYERS))
    images = jax.random.uniform(keys[0], (args.runs, args.batch, 24, 32, 3))
    kernels = tuple(0.1 * jax.random.normal(k, (args.runs, *w, c_in, c_out))
                    for k, (w, _, c_in, c_out) in zip(keys[1:], LAYERS))
    layouts = ("channel_major", "offset_major", "two_stage")
    timings = timed({layout: (lambda ks, x, layout=layout: jnp.sum(camera(layout, ks, x) ** 2)) for layout in layouts},
                    (kernels, images), args.repeats)
    reference = np.asarray(jax.jit(jax.vmap(lambda ks, x: camera("lax", ks, x)))(kernels, images))
    for layout in layouts:
        got = np.asarray(jax.jit(jax.vmap(lambda ks, x, layout=layout: camera(layout, ks, x)))(kernels, images))
        timings[layout]["max_abs_diff_vs_lax"] = float(np.max(np.abs(got - reference)))
    med = {layout: timings[layout]["median_s"] for layout in layouts}
    next_images = jax.random.uniform(keys[0], images.shape, minval=-1.0)
    pairs = pair_times(layouts[:2], kernels, images, next_images, args.repeats)
    first = first_layer_times(args.runs, args.batch, args.repeats)
    dev = jax.devices()[0]
    res = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "device": {"platform": dev.platform, "device_kind": dev.device_kind}, "jax": jax.__version__,
           "runs": args.runs, "batch": args.batch, "repeats": args.repeats, "warmups": 2,
           "layouts": timings,
           "offset_over_channel_speedup": med["channel_major"] / med["offset_major"],
           "pairs": pairs,
           "first_layer": first,
           "joint_over_split_speedup": {
               k: pairs[f"{k}_split"]["median_s"] / pairs[f"{k}_joint"]["median_s"] for k in layouts[:2]},
           "two_stage_over_offset_speedup": med["offset_major"] / med["two_stage"]}
    for layout in layouts:
        r = res["layouts"][layout]
        print(f"{layout:<14} compile {r['compile_s']:6.1f} s  median {1e3 * r['median_s']:9.2f} ms  "
              f"max |diff| vs lax {r['max_abs_diff_vs_lax']:.2e}")
    print(f"offset-major / channel-major speed-up: {res['offset_over_channel_speedup']:.2f}x "
          f"({dev.device_kind}, {args.runs} runs x {args.batch} images)")
    print(f"two-stage / offset-major speed-up: {res['two_stage_over_offset_speedup']:.2f}x")
    for layout in layouts[:2]:
        print(f"{layout:<14} obs + next_obs: two passes {1e3 * pairs[f'{layout}_split']['median_s']:9.2f} ms, one pass "
              f"{1e3 * pairs[f'{layout}_joint']['median_s']:9.2f} ms ({res['joint_over_split_speedup'][layout]:.2f}x)")
    for variant, r in first.items():
        print(f"conv1 on uint8 images, {variant:<14} median {1e3 * r['median_s']:9.2f} ms  "
              f"max |diff| vs lax {r['max_abs_diff_vs_lax']:.2e}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
