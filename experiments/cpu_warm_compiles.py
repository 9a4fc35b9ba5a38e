"""Every program a sweep's process compiles or reads from the compile cache, with its seconds, its thread and the
package's last three frames that asked for it: the sweep's main, run in-process, with
``jax._src.compiler.compile_or_get_cached`` wrapped; the list is printed when the sweep ends
(``rsprior_jax.__main__.finish``), one line per program.

    RSPRIOR_JAX_CACHE=... python experiments/cpu_warm_compiles.py --env env1 --preset tiny ... > compiles.txt
"""
import os
import runpy
import sys
import threading
import time
import traceback

import jax._src.compiler as compiler

import rsprior_jax.__main__ as cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "rsprior_jax")
seen = []
_compile, _finish = compiler.compile_or_get_cached, cli.finish


def compile_or_get_cached(backend, computation, *args, **kwargs):
    t = time.perf_counter()
    out = _compile(backend, computation, *args, **kwargs)
    frames = [f"{os.path.relpath(f.filename, ROOT)}:{f.lineno}:{f.name}" for f in traceback.extract_stack()
              if f.filename.startswith(PKG)]
    name = str(computation.operation.attributes["sym_name"]) if hasattr(computation, "operation") else "?"
    seen.append((time.perf_counter() - t, name, threading.current_thread().name, frames[-3:]))
    return out


def finish(code):
    for seconds, name, thread, frames in seen:
        print(f"{seconds:7.3f} {name:30s} {thread:14s} {' <- '.join(reversed(frames))}")
    print(f"{len(seen)} programs, {sum(s for s, *_ in seen):.3f} s")
    _finish(code)


compiler.compile_or_get_cached = compile_or_get_cached
cli.finish = finish
sys.argv = ["rsprior_jax.sweep", *sys.argv[1:]]
runpy.run_module("rsprior_jax.sweep", run_name="__main__")
