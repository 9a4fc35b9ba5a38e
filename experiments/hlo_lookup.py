"""Where the instructions a profile names live in the training chunk's optimised program.

A GPU profile (``bench --sections profile``) names kernels by the HLO instruction that launched them
(e.g. ``loop_dynamic_update_slice_fusion.81``), but the text of ``compiled.as_text()`` is taken before XLA's last
passes (command buffers among them), so some of those names are not in it. This script compiles the chunk of a
preset (``--set`` items as the bench's) with XLA's dump of the optimised module, then for each ``--names`` entry
prints its definition, its JAX op (for a fusion or a call, such as a command buffer, the JAX ops and the opcodes
of what it holds), the computation that holds it and the chain of ``while`` / ``conditional`` /
``call`` / ``fusion`` instructions that lead from the entry computation to that computation (with a ``while``'s
known trip count where XLA gives one). Same config, same compiler, same names: run it on the machine and jax of
the profile. The JSON goes to ``--out``.

    python experiments/hlo_lookup.py --set num_seeds=24 conv_impl=slices state_update_mode=coalesce \\
        --names loop_dynamic_update_slice_fusion.81 --out hlo_lookup.json
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import sys
import tempfile


def computations(text: str) -> dict:
    """{computation name: its lines} of an HLO module's text."""
    out, name = {}, None
    for line in text.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) \(.*\{\s*$", line)
        if m:
            name = m.group(1)
            out[name] = [line]
        elif name is not None:
            out[name].append(line)
            if line.strip() == "}":
                name = None
    return out


def opcode(line: str) -> str | None:
    """The opcode of an HLO instruction's line (the word before its operand list)."""
    m = re.search(r"\s([a-z][\w\-]*)\((?:%|\))", line)
    return m.group(1) if m else None


def call_graph(text: str):
    """-> (computations, entry computation, {instruction: (computation, line)},
    {called computation: [(caller computation, instruction name, line)]})."""
    comps = computations(text)
    entry = next((m.group(1) for m in re.finditer(r"^ENTRY %?([\w.\-]+) ", text, re.M)), None)
    defined = {}
    callers = {}
    for comp, lines in comps.items():
        for line in lines[1:]:
            m = re.match(r"^\s*(?:ROOT )?%?([\w.\-]+) = ", line)
            if not m:
                continue
            defined[m.group(1)] = (comp, line.strip())
            for called in re.findall(r"(?:calls|body|condition|to_apply|branch_computations|true_computation|"
                                     r"false_computation)=(\{[^}]*\}|%?[\w.\-]+)", line):
                for c in called.strip("{}").replace("%", "").split(","):
                    callers.setdefault(c.strip(), []).append((comp, m.group(1), line.strip()))
    return comps, entry, defined, callers


def chain(comp: str, entry: str, callers: dict) -> list:
    """The ``while`` / ``conditional`` / ``call`` / ``fusion`` instructions from the entry computation to `comp`."""
    path, seen = [], set()
    while comp != entry and comp in callers and comp not in seen:
        seen.add(comp)
        parent, inst, line = callers[comp][0]
        trip = re.search(r'"known_trip_count":\{"n":"(\d+)"\}', line)
        op = re.search(r'op_name="([^"]+)"', line)
        branch = re.search(r"(true|false)_computation=%?" + re.escape(comp) + r"\b", line)
        listed = re.search(r"branch_computations=\{([^}]*)\}", line)  # index 0 is a boolean's false
        names = [c.strip().lstrip("%") for c in listed.group(1).split(",")] if listed else []
        where = branch.group(1) if branch else (names.index(comp) if comp in names else None)
        path.append({"instruction": inst, "in": parent, "opcode": opcode(line),
                     "trip_count": int(trip.group(1)) if trip else None, "op": op.group(1) if op else None,
                     **({"branch": where} if where is not None else {})})
        comp = parent
    return path[::-1]


def lookup(text: str, names) -> dict:
    comps, entry, defined, callers = call_graph(text)

    underscored = {k.replace(".", "_"): k for k in defined}  # a trace may write '.' as '_'
    out = {}
    for name in names:
        key = name if name in defined else underscored.get(name.replace(".", "_"))
        if key is None:
            out[name] = {"found": False}
            continue
        comp, line = defined[key]
        op = re.search(r'op_name="([^"]+)"', line)
        fused_ops, body_opcodes = [], {}
        called = re.search(r"(?:calls|to_apply)=%?([\w.\-]+)", line)
        if called and called.group(1) in comps:  # a fusion or a call (a command buffer): what it holds
            lines = comps[called.group(1)][1:]
            fused_ops = sorted({m.group(1) for m in re.finditer(r'op_name="([^"]+)"', "\n".join(lines))})
            for op_code in filter(None, map(opcode, lines)):
                body_opcodes[op_code] = body_opcodes.get(op_code, 0) + 1
        out[name] = {"found": True, "name": key, "definition": line.split(", metadata=")[0][:600],
                     "op": op.group(1) if op else None, "fused_ops": fused_ops[:20 if not body_opcodes else 200],
                     "body_opcodes": body_opcodes, "computation": comp, "chain": chain(comp, entry, callers)}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="default")
    p.add_argument("--set", nargs="*", default=None, metavar="NAME=VALUE")
    p.add_argument("--names", nargs="+", required=True, help="HLO instruction names (as a profile gives them)")
    p.add_argument("--out", default=None, help="JSON file")
    p.add_argument("--save-module", default=None, metavar="PATH.gz", help="also keep the optimised module, gzipped")
    args = p.parse_args(argv)
    dump = tempfile.mkdtemp(prefix="hlo_dump_")
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_dump_to={dump} --xla_dump_hlo_as_text"
                               " --xla_dump_hlo_module_re=.*chunk.*").strip()
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    import jax

    jax.config.update("jax_enable_compilation_cache", False)  # a cache hit would compile (and dump) nothing
    from rsprior_jax import options as O
    from rsprior_jax.train import init_args, make_train

    cfg, hypers = O.build(args.preset, set=O.parse_pairs(args.set, "--set"))
    trainer = make_train(cfg)
    runs = trainer.init(*init_args(cfg, hypers, 0))
    trainer.chunk.lower(runs).compile()
    files = sorted(glob.glob(os.path.join(dump, "*chunk*after_optimizations.txt")), key=os.path.getsize)
    if not files:
        raise SystemExit(f"no optimised chunk module in the dump {dump}")
    text = open(files[-1]).read()
    if args.save_module:
        import gzip

        with gzip.open(args.save_module, "wt") as f:
            f.write(text)
    res = {"device": str(jax.devices()[0]), "jax": jax.__version__, "preset": args.preset, "set": args.set,
           "module": os.path.basename(files[-1]), "lookup": lookup(text, args.names)}
    print(json.dumps(res, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
