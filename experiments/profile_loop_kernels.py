"""The kernels of a profiled chunk's State-Net gradient steps, by size: from a ``bench --sections profile`` JSON
whose kernel list is complete (``--profile-top`` above the number of kernels), the kernels whose JAX op lies in the
gradient steps' loop (``vmap()/while/body``, the update's ``lax.scan`` under the vmap over runs), their launches and
time per gradient step, in bands of time per launch. `--steps`: the gradient steps in the traced chunk (programs x
``state_update_steps``; the 10-run default chunk with its first grouped release: 3 programs of 300).

    python experiments/profile_loop_kernels.py bench_profile.json --steps 900 --out loop_kernels.json
"""

from __future__ import annotations

import argparse
import json

BANDS_US = (5, 10, 20, 50)  # upper edges of the bands of time per launch, microseconds (the last band: above)
LOOP = "vmap()/while/body"


def loop_kernels(profile: dict, steps: int) -> dict:
    chunk = profile["profile"]["with_update"]
    top = chunk["top"]
    loop = [k for k in top if LOOP in (k.get("op") or "")]
    bands = {f"<{b}us": {"launches_per_step": 0.0, "ms_per_step": 0.0} for b in BANDS_US}
    bands[f">={BANDS_US[-1]}us"] = {"launches_per_step": 0.0, "ms_per_step": 0.0}
    for k in loop:
        per_us = 1e3 * k["total_ms"] / k["count"]
        band = next((f"<{b}us" for b in BANDS_US if per_us < b), f">={BANDS_US[-1]}us")
        bands[band]["launches_per_step"] += k["count"] / steps
        bands[band]["ms_per_step"] += k["total_ms"] / steps
    return {
        "chunk_s": chunk["chunk_s"], "kernels_ms": chunk["total_ms"], "kernels_listed": len(top),
        "kernels_ms_listed": sum(k["total_ms"] for k in top), "steps": steps,
        "loop_kernels": len(loop), "loop_launches_per_step": sum(k["count"] for k in loop) / steps,
        "loop_ms_per_step": sum(k["total_ms"] for k in loop) / steps, "bands": bands,
        "largest": [
            {"name": k["name"], "op": k["op"].split(LOOP + "/")[-1], "ms": k["total_ms"], "launches": k["count"]}
            for k in sorted(loop, key=lambda k: -k["total_ms"])[:12]
        ],
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("profile", help="bench_profile JSON (its kernel list complete)")
    p.add_argument("--steps", type=int, required=True, help="gradient steps in the traced chunk")
    p.add_argument("--out", default=None, help="JSON file")
    args = p.parse_args(argv)
    if args.steps < 1:
        raise SystemExit("error: --steps must be at least 1")
    with open(args.profile) as f:
        res = loop_kernels(json.load(f), args.steps)
    if res["kernels_ms_listed"] < 0.99 * res["kernels_ms"]:
        raise SystemExit(f"error: the profile lists {res['kernels_ms_listed']:.1f} of {res['kernels_ms']:.1f} ms of "
                         "kernels: rerun it with a larger --profile-top")
    print(f"{res['loop_kernels']} kernels in the gradient steps: {res['loop_launches_per_step']:.1f} launches and "
          f"{res['loop_ms_per_step']:.3f} ms of kernel time per step")
    for band, b in res["bands"].items():
        print(f"  {band:>7}: {b['launches_per_step']:6.1f} launches, {b['ms_per_step']:.3f} ms per step")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
