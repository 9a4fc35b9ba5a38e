"""The profile section (``bench --sections profile``; bench.py's module doc): Perfetto traces of one
training chunk without and one with a State-Net update, and their kernels ranked by time."""

from __future__ import annotations

import collections
import glob
import gzip
import json
import os
import re
import shutil
import time

import jax
import numpy as np

from rsprior_jax import config as C
from rsprior_jax.drivers.loop import budget_reached
from rsprior_jax.drivers.measure import WARMUP_RUNS, note
from rsprior_jax.schedule import chunk_limit
from rsprior_jax.train import init_args, make_train

CONTAINERS = ("while", "cond", "call", "conditional")


def hlo_ops(hlo_text: str) -> dict:
    """{instruction name: its JAX op name (``metadata op_name``)} of an optimised HLO module's text, each name also
    with '.' as '_' (how GPU kernels of fusions are named)."""
    out = {}
    for m in re.finditer(r"^\s*(?:ROOT )?%?([\w.\-]+) = [^\n]*?metadata=\{[^}\n]*?op_name=\"([^\"]+)\"", hlo_text,
                         re.MULTILINE):
        out[m.group(1)] = out[m.group(1).replace(".", "_")] = m.group(2)
    return out


def hlo_instructions(hlo_text: str, width: int = 200) -> dict:
    """{instruction name: its definition (shape, opcode, operands; at most `width` characters, no metadata)} of an
    optimised HLO module's text, each name also with '.' as '_'."""
    out = {}
    for m in re.finditer(r"^\s*(?:ROOT )?%?([\w.\-]+) = ([^\n]*)$", hlo_text, re.MULTILINE):
        text = m.group(2).split(", metadata=")[0][:width]
        out[m.group(1)] = out[m.group(1).replace(".", "_")] = text
    return out


def top_kernels(trace_dir: str, top: int = 15, ops: dict | None = None, instructions: dict | None = None,
                per_kernel: int = 3) -> dict:
    """The kernels of the Perfetto trace under `trace_dir`, ranked by total time.

    Kernels: the complete events of device processes ("/device:..."); where there are none (a CPU
    backend), those of the host's non-Python threads (the XLA ops), less the executor's own wrapper
    events (C++ names, "A::B"). Returns {"source", "total_ms", "top": [{name, op, total_ms, count, share,
    container, hlo_ops}]}; ``op``: the JAX op the kernel came from (`ops`, ``hlo_ops`` of the compiled program),
    ``share`` of the ranked events' total, ``container`` for while/cond/call ops, whose time includes their bodies'
    ops (also listed on their own); ``hlo_ops``: the `per_kernel` HLO instructions that launched the kernel most
    (by time; the events' ``hlo_op`` argument, where the trace has one), each {hlo_op, op, hlo, total_ms, count}
    with its JAX op and its definition (`instructions`, ``hlo_instructions``) where known: a library kernel
    (cuDNN, cuBLAS) or a copy carries no op of its own, its instruction does.
    """
    files = glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True)
    if not files:
        raise FileNotFoundError(f"no Perfetto trace (*.trace.json.gz) under {trace_dir}")
    with gzip.open(max(files, key=os.path.getmtime), "rt") as f:
        data = json.load(f)
    events = data["traceEvents"] if isinstance(data, dict) else data
    meta = lambda kind: {(e["pid"], e.get("tid")) if kind == "thread_name" else e["pid"]: e["args"]["name"]
                         for e in events if e.get("ph") == "M" and e.get("name") == kind}
    procs, threads = meta("process_name"), meta("thread_name")
    complete = [e for e in events if e.get("ph") == "X"]
    device = [e for e in complete if str(procs.get(e["pid"], "")).startswith("/device:")]
    if device:
        kernels, source = device, "device"
    else:
        kernels = [e for e in complete if threads.get((e["pid"], e.get("tid"))) != "python" and "::" not in e["name"]]
        source = "host threads"
    total, count = collections.Counter(), collections.Counter()
    by_op = collections.defaultdict(collections.Counter)  # kernel name -> {hlo_op: ms}
    op_count = collections.Counter()  # (kernel name, hlo_op) -> launches
    for e in kernels:
        total[e["name"]] += e.get("dur", 0) / 1e3
        count[e["name"]] += 1
        hlo_op = (e.get("args") or {}).get("hlo_op")
        if hlo_op:
            by_op[e["name"]][hlo_op] += e.get("dur", 0) / 1e3
            op_count[e["name"], hlo_op] += 1
    ranked = sum(total.values())
    ops, instructions = ops or {}, instructions or {}
    sources = lambda name: [{"hlo_op": h, "op": ops.get(h), "hlo": instructions.get(h), "total_ms": ms,
                             "count": op_count[name, h]} for h, ms in by_op[name].most_common(per_kernel)]
    rows = [{"name": name, "op": ops.get(name.removeprefix("end: ")), "total_ms": ms, "count": count[name],
             "share": ms / ranked if ranked else None, "container": name.split(".")[0] in CONTAINERS,
             "hlo_ops": sources(name)}
            for name, ms in total.most_common(top)]
    return {"source": source, "total_ms": ranked, "top": rows}


def bench_profile(config, out_dir: str, seed: int = 0, top: int = 15, warmup_chunks: int = WARMUP_RUNS,
                  on_kind=None) -> dict:
    """A profiler trace of one training chunk without and one with a State-Net update (see the module doc).

    Only those two chunks are traced: the chunks between run untraced, each from a copy of its input kept on the
    device, and the first chunk that holds an update is run again from that copy under the trace (the same inputs,
    so the same program; its kind is checked again). ``on_kind(part)``, if given, gets the result so far after each
    kept chunk, so a process stopped at a time limit keeps what it traced."""
    if os.path.isdir(out_dir) and os.listdir(out_dir):
        if not glob.glob(os.path.join(out_dir, "*", "plugins", "profile")):
            raise ValueError(f"--profile-dir {out_dir} holds files other than traces of this benchmark; "
                             "name an empty or new folder.")
        shutil.rmtree(out_dir)
    trainer = make_train(config)
    runs = trainer.init(*init_args(config, C.hypers(), seed))
    t0 = time.perf_counter()
    compiled = trainer.chunk.lower(runs).compile()
    note(f"profile: training chunk compiled in {time.perf_counter() - t0:.1f} s")
    text = compiled.as_text()
    ops, instructions = hlo_ops(text), hlo_instructions(text)
    limit = chunk_limit(config, trainer.env.config.max_steps)
    done = budget_reached(config.episodes)
    for _ in range(warmup_chunks):
        runs, metrics = compiled(runs)
        jax.block_until_ready(metrics)
    note(f"profile: {warmup_chunks} warm-up chunks done")
    head = {"num_runs": config.num_seeds, "chunk_steps": config.chunk_steps, "num_envs": config.num_envs,
            "warmup_chunks": warmup_chunks}
    updates = lambda r: int(np.asarray(r.state_updates).sum())
    kind_of = lambda before, after: "with_update" if updates(after) > before else "without_update"
    kept, chunk = {}, warmup_chunks

    def traced(start, number):
        """Run one chunk from `start` under the trace, keep its trace if its kind is new -> the runs after it."""
        where = os.path.join(out_dir, f"chunk_{number:04d}")
        before = updates(start)
        t_trace = time.perf_counter()
        with jax.profiler.trace(where, create_perfetto_trace=True):
            t0 = time.perf_counter()
            after, metrics = compiled(start)
            jax.block_until_ready(metrics)
            seconds = time.perf_counter() - t0
        kind = kind_of(before, after)
        note(f"profile: chunk {number} ({kind}) traced: {seconds:.2f} s to run, "
             f"{time.perf_counter() - t_trace:.1f} s with the trace written")
        if kind in kept:
            shutil.rmtree(where)
        else:
            t0 = time.perf_counter()
            ranked = top_kernels(where, top, ops, instructions)
            kept[kind] = {"chunk": number, "chunk_s": seconds, "trace_dir": where, **ranked}
            note(f"profile: chunk {number} ({kind}) kernels ranked in {time.perf_counter() - t0:.1f} s")
            if on_kind is not None:
                on_kind({**head, **kept})
        return after

    while len(kept) < 2 and chunk < limit and not done(runs):
        chunk += 1
        if not kept:  # the first chunk after the warm-up is traced, whichever kind it is
            runs = traced(runs, chunk)
            continue
        saved = jax.tree.map(lambda x: x.copy(), runs)  # the chunk donates its input
        before = updates(runs)
        runs, metrics = compiled(runs)
        jax.block_until_ready(metrics)
        if kind_of(before, runs) not in kept:
            runs = traced(saved, chunk)  # the missing kind: this chunk again, from its input, traced
        del saved
    return {**head, **kept}
