"""The ``copy`` instructions of an optimised HLO module, by the computation that holds them: how many, of which
shapes and bytes, what they copy (a parameter's tuple element, another instruction), and the chain of ``while`` /
``conditional`` instructions from the entry to their computation (a copy in a ``while`` body runs once per trip; in a
conditional's branch, when that branch is taken). XLA inserts such copies where a loop or a branch would otherwise
write a buffer another value still reads; on the GPU each is a device-to-device memcpy of its own.

The module: a text file (or gzipped), as ``experiments/hlo_lookup.py --save-module`` keeps it.

    python experiments/hlo_copies.py chunk_module.txt.gz --out hlo_copies.json
"""

from __future__ import annotations

import argparse
import collections
import gzip
import importlib.util
import json
import os
import re

_spec = importlib.util.spec_from_file_location("hlo_lookup", os.path.join(os.path.dirname(__file__), "hlo_lookup.py"))
hlo_lookup = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hlo_lookup)

COPY = re.compile(r"^\s*(?:ROOT )?%?(?P<name>[\w.\-]+) = (?P<shape>\S+) copy\(%?(?P<src>[^)\s,]+)\)")
BYTES = {"f32": 4, "s32": 4, "u32": 4, "f16": 2, "bf16": 2, "u8": 1, "s8": 1, "pred": 1, "f64": 8, "s64": 8, "u64": 8}


def shape_bytes(shape: str) -> int:
    m = re.match(r"(\w+)\[([\d,]*)\]", shape)
    if not m:
        return 0
    n = 1
    for d in filter(None, m.group(2).split(",")):
        n *= int(d)
    return n * BYTES.get(m.group(1), 4)


def copies(text: str) -> dict:
    comps, entry, defined, callers = hlo_lookup.call_graph(text)
    out = []
    for comp, lines in comps.items():
        found = [COPY.match(line) for line in lines[1:]]
        found = [m for m in found if m]
        if not found:
            continue
        sources = collections.Counter()
        for m in found:
            name, _, element = m["src"].partition("#")  # `arg_tuple.8#3`: element 3 of a tuple
            src_line = defined.get(name, (None, ""))[1]
            kind = hlo_lookup.opcode(src_line) or ("parameter" if " parameter(" in src_line else "?")
            sources[f"{kind} element" if element else kind] += 1
        shapes = collections.Counter(m["shape"].split("{")[0] for m in found)
        out.append({
            "computation": comp, "copies": len(found), "bytes": sum(shape_bytes(m["shape"]) for m in found),
            "sources": dict(sources.most_common()), "shapes": dict(shapes.most_common(12)),
            "chain": [{k: v for k, v in step.items() if k in ("instruction", "opcode", "trip_count", "branch", "op")}
                      for step in hlo_lookup.chain(comp, entry, callers)],
        })
    out.sort(key=lambda c: -c["copies"])
    return {"entry": entry, "copies": sum(c["copies"] for c in out), "computations": out}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("module", help="optimised HLO module text (.txt or .gz)")
    p.add_argument("--out", default=None, help="JSON file")
    args = p.parse_args(argv)
    opener = gzip.open if args.module.endswith(".gz") else open
    with opener(args.module, "rt") as f:
        res = copies(f.read())
    print(f"{res['copies']} copies in {len(res['computations'])} computations")
    for c in res["computations"][:12]:
        where = " > ".join(f"{s['opcode']}" + (f"[{s['trip_count']}]" if s.get("trip_count") else "")
                           + (f"({s['branch']})" if s.get("branch") else "") for s in c["chain"])
        print(f"  {c['copies']:4d} copies, {c['bytes']:>10,d} B  {c['computation']}  in: {where or 'entry'}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
