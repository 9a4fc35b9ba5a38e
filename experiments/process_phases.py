"""Where a process's wall goes outside its own work: run a module's ``__main__`` (as ``python -m MODULE ARGS``)
under cProfile of the main thread, and time its phases from this process's start: the module's main returned, the
exit handlers (threads' joins and ``atexit``, each one the module registers timed) ran, and (in the parent) the
process ended; each line of its output is stamped too. Writes JSON with those stamps and the main thread's top
functions by cumulative time (where the time before the first chunk and after the last goes), and the profile
itself beside it (JSON path + ".prof").

    python experiments/process_phases.py --json phases.json --top 40 -- rsprior_jax.sweep --env env1 ...

The child runs the module in-process (``runpy``), so what it does is what ``python -m`` does; cProfile slows the
Python-heavy parts (tracing) somewhat, not the device's work. Every other thread the module starts has its start and
end stamped and, on Python 3.11, a profile of its own (JSON path + ".prof." + the thread's name; from 3.12 cProfile
allows one profile at a time, the main thread's); a wait on one shows in the main thread's profile as its ``join``
or ``acquire``. A command that ends in ``rsprior_jax.__main__.finish``
(no teardown) returns its main where that is called.
"""
import argparse
import atexit
import json
import os
import subprocess
import sys
import time

CHILD = "RSPRIOR_PHASES_CHILD"


def child(module, args, prof_path, stamps_path):
    import cProfile
    import runpy
    t0 = float(os.environ[CHILD])
    stamps = {"child_started_s": time.time() - t0}

    def at_last():  # registered first, so it runs after every other exit handler
        stamps["atexit_done_s"] = time.time() - t0
        with open(stamps_path, "w") as f:
            json.dump(stamps, f)

    atexit.register(at_last)
    handlers = stamps.setdefault("exit_handler_s", {})
    register = atexit.register

    def timed_register(fn, *a, **kw):  # each exit handler the module registers, timed when it runs
        name = f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"

        def timed(*a2, **kw2):
            t = time.perf_counter()
            try:
                return fn(*a2, **kw2)
            finally:
                handlers[name] = round(handlers.get(name, 0.0) + time.perf_counter() - t, 4)
        timed.__wrapped__ = fn
        register(timed, *a, **kw)
        return fn

    atexit.register = timed_register
    sys.argv = [module, *args]
    prof = cProfile.Profile()

    def main_returned():
        if "main_returned_s" not in stamps:
            prof.disable()
            stamps["main_returned_s"] = time.time() - t0
            prof.dump_stats(prof_path)
            stamps["profile_written_s"] = time.time() - t0

    import threading
    run = threading.Thread.run

    def profiled_run(self):  # every other thread under a profile of its own, written when it ends
        t_start = time.time() - t0
        own = cProfile.Profile()
        try:
            own.enable()
        except ValueError:  # Python 3.12+: one cProfile at a time (sys.monitoring), the main thread's; stamps only
            own = None
        try:
            run(self)
        finally:
            if own is not None:
                own.disable()
                name = "".join(c if c.isalnum() or c in "-_" else "_" for c in self.name)
                own.dump_stats(f"{prof_path}.{name}")
            threads.append({"name": self.name, "started_s": t_start, "ended_s": time.time() - t0,
                            "profiled": own is not None})

    threads = stamps.setdefault("threads", [])
    threading.Thread.run = profiled_run
    prof.enable()
    import rsprior_jax.__main__ as cli  # its finish(), which ends the process without the teardown: its start is
    real_finish = cli.finish            # where the main returned

    def finish(code):
        main_returned()
        real_finish(code)

    cli.finish = finish
    code = 0
    try:
        if module in ("rsprior_jax", "rsprior_jax.__main__"):  # runpy would run a second copy of the module whose
            finish(cli.main(args))                          # finish is not the one timed here
        else:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        main_returned()
    sys.exit(code)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", required=True, help="where the stamps and the top functions go")
    p.add_argument("--top", type=int, default=40, help="functions by cumulative time to keep")
    p.add_argument("module")
    p.add_argument("args", nargs=argparse.REMAINDER)
    a = p.parse_args()
    args = a.args[1:] if a.args[:1] == ["--"] else a.args
    prof_path, stamps_path = a.json + ".prof", a.json + ".stamps"
    t0 = time.time()
    env = dict(os.environ, **{CHILD: repr(t0)})
    child_proc = subprocess.Popen([sys.executable, __file__, "--child", a.module, prof_path, stamps_path, *args],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    lines = []  # the child's output lines, each with its time since the start
    for raw in child_proc.stdout:
        for part in raw.decode(errors="replace").replace("\r", "\n").splitlines():
            if part.strip():
                lines.append([round(time.time() - t0, 3), part])
                print(f"{lines[-1][0]:9.3f} {part}", flush=True)
    code = child_proc.wait()
    ended = time.time() - t0
    with open(stamps_path) as f:
        stamps = json.load(f)
    import pstats
    st = pstats.Stats(prof_path)
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][3])[:a.top]
    top = [{"function": f"{os.path.relpath(f) if f.startswith(os.getcwd()) else f}:{line}({name})",
            "calls": nc, "tottime_s": round(tt, 4), "cumtime_s": round(ct, 4)}
           for (f, line, name), (cc, nc, tt, ct, _) in rows]
    out = {"command": ["python", "-m", a.module, *args], "exit_code": code, **stamps, "process_ended_s": ended,
           "teardown_after_atexit_s": ended - stamps.get("atexit_done_s", ended),
           "exit_handlers_s": stamps.get("atexit_done_s", ended) - stamps["profile_written_s"], "lines": lines[:500],
           "top": top}
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k not in ("top", "lines")}, indent=1))
    sys.exit(code)


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[5:], sys.argv[3], sys.argv[4])
    else:
        main()
