"""Where XLA's compile time goes, from its own timers: a log written with ``TF_CPP_MIN_LOG_LEVEL=0`` and
``TF_CPP_VMODULE`` naming the compiler's files at level 1 (``gpu_compiler=1,nvptx_compiler=1,hlo_pass_pipeline=1``
on a GPU; ``cpu_compiler=1,...`` on the CPU). Each timer line reads ``<file>:<line>] <label> time: <t> (<us> us)``.

The labels are summed over the log, by file and label with the module name taken out (``[jit_chunk]``,
``#module=...#``, ``for jit_chunk``), and, for the HLO passes (``HLO pass: NAME``), by pass. Timers nest (a
pipeline's time holds its passes'), so the totals are listings, not a partition. `--module`: also the timers of
the modules whose name holds this string alone (e.g. ``chunk``), and their passes (each pass line is given the module
whose pipeline its thread last began: compiles in threads side by side stay apart).

    python experiments/compile_phases.py bench.err --module chunk --out compile_phases.json
"""

from __future__ import annotations

import argparse
import collections
import json
import re

PIPELINE = re.compile(r"^\S+ \S+\s+(?P<tid>\d+) \S+\] Running HLO pass pipeline on module (?P<m>[^:]+):")
LINE = re.compile(r"^\S+ \S+\s+(?P<tid>\d+)\s(?P<file>[\w.]+):\d+\] (?P<label>.*?) time: [\d.]+ \w+ \((?P<us>\d+) us\)")
PASS = re.compile(r"^HLO pass: (?P<name>.+)$")
MODULE = re.compile(r"\[(?P<m>[^\]]+)\]|#module=(?P<m2>[^,#]+)|(?<=\bfor )(?P<m3>jit_\w+)")


def module_of(label: str) -> str | None:
    m = MODULE.search(label)
    return next((g for g in m.groups() if g), None) if m else None


def phases(lines, module: str | None = None, top: int = 40) -> dict:
    labels = collections.Counter()
    passes = collections.Counter()
    in_module = collections.Counter()
    modules = collections.Counter()
    module_passes = collections.Counter()
    current = {}  # thread id -> the module whose pass pipeline it runs (compiles may run in threads side by side)
    n = 0
    for line in lines:
        pipe = PIPELINE.search(line)
        if pipe:
            current[pipe["tid"]] = pipe["m"]
            continue
        m = LINE.search(line)
        if not m:
            continue
        n += 1
        label, us = m["label"], int(m["us"])
        p = PASS.match(label)
        if p:
            passes[p["name"]] += us
            if module and module in current.get(m["tid"], ""):
                module_passes[p["name"]] += us
            continue
        name = module_of(label)
        key = f"{m['file']}: {MODULE.sub('<module>', label)}"
        labels[key] += us
        if name:
            modules[name] = max(modules[name], us)  # its longest timer: roughly the module's whole compile
            if module and module in name:
                in_module[key] += us
    to_s = lambda c: [{"what": k, "s": v / 1e6} for k, v in c.most_common(top)]
    return {
        "timer_lines": n, "labels": to_s(labels), "passes": to_s(passes),
        "passes_total_s": sum(passes.values()) / 1e6, "modules_longest_timer": to_s(modules),
        "module": module, "module_labels": to_s(in_module) if module else None,
        "module_passes": to_s(module_passes) if module else None,
        "module_passes_total_s": sum(module_passes.values()) / 1e6 if module else None,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="a log with XLA's timer lines")
    p.add_argument("--module", default=None, help="list the timers of the modules whose name holds this alone")
    p.add_argument("--top", type=int, default=40, help="entries kept per listing")
    p.add_argument("--out", default=None, help="JSON file")
    args = p.parse_args(argv)
    with open(args.log, errors="replace") as f:
        res = phases(f, args.module, args.top)
    if not res["timer_lines"]:
        raise SystemExit(f"error: no timer lines in {args.log} (TF_CPP_MIN_LOG_LEVEL=0 and TF_CPP_VMODULE set?)")
    print(f"{res['timer_lines']} timer lines; HLO passes {res['passes_total_s']:.1f} s in all")
    for row in (res["module_labels"] or res["labels"])[:15]:
        print(f"  {row['s']:8.2f} s  {row['what']}")
    for row in (res["module_passes"] or res["passes"])[:10]:
        print(f"  {row['s']:8.2f} s  pass {row['what']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
