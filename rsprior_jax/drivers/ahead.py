"""A trainer's chunk, ``init`` and evaluation compiled ahead, each in a thread of its own, while the caller makes the
probe set: XLA compiles without holding the GIL, so on a machine with cores to spare a cold start waits for about the
longest of the compiles rather than their sum (the evaluation's is otherwise paid after the last chunk, and ``init``'s
after the probe set).

The executables are those ``jax.jit`` would build for the same arguments (the same lowering; the persistent compile
cache serves both), and ``Trainer.chunk`` keeps its shapes and dtypes from one chunk to the next, so the chunk's
compiled program takes its own output. The threads are not daemons: a process that stops or fails before its first
chunk exits once the compiles in flight have finished (one that exited while XLA compiles aborts), and a second stop
signal still ends it at once (``loop.StopSignals``).
"""

from __future__ import annotations

import dataclasses
import threading

import jax

from rsprior_jax import exports
from rsprior_jax.bound_jit import BoundJit, _Bound


class Compiling:
    """``fn.lower(*args).compile()`` in a thread of its own; ``get()`` waits and returns the executable, or raises what
    the compile raised. With an `identity` (what the program is built from: ``trainer_identity(trainer)``) the
    program is lowered from its kept trace when there is one (``exports.lower``)."""

    def __init__(self, name: str, fn, *args, identity: tuple | None = None, donate_argnums: tuple = ()):
        self._out, self._error = None, None
        self._thread = threading.Thread(target=self._run, args=(name, fn, args, identity, donate_argnums),
                                        name=f"compile-{name}")
        self._thread.start()

    def _run(self, name, fn, args, identity, donate_argnums):
        try:
            self._out = _lower(name, fn, args, identity, donate_argnums).compile()
        except BaseException as e:  # handed to the caller by get()
            self._error = e

    def get(self):
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._out


def _lower(name, fn, args, identity, donate_argnums):
    if identity is None:
        return fn.lower(*args)
    if isinstance(fn, BoundJit):  # its consts are arguments of the kept program, bound again after
        return _Bound(exports.lower(name, fn.fn, args + fn.consts.shapes, identity, donate_argnums), fn.consts)
    return exports.lower(name, fn, args, identity, donate_argnums)


def trainer_identity(trainer) -> tuple:
    """What `trainer`'s programs are built from, besides this package's source: its config and its arena's compiled
    model (the MJB bytes, which hold every file the arena includes)."""
    return (repr(trainer.config), exports.model_bytes(trainer.env.spec.model))


@dataclasses.dataclass(frozen=True)
class Ahead:
    chunk: Compiling  # get() -> the compiled ``trainer.chunk`` (runs -> runs, metrics)
    init: Compiling  # get() -> the compiled ``trainer.init`` (keys, hypers -> runs)
    evaluate: Compiling  # get() -> the compiled ``trainer.evaluate`` (runs, key -> evaluation)


def _placed(tree, sharding):
    """`tree`'s shapes and dtypes (``jax.ShapeDtypeStruct`` leaves), every leaf placed by `sharding`."""
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), tree)


def _runs_of(init, init_args, sharding=None):
    """The shapes of the runs ``init(*init_args)`` makes (``jax.eval_shape``: nothing is computed), every leaf placed
    by `sharding` where given."""
    runs = jax.eval_shape(init, *init_args)
    return runs if sharding is None else _placed(runs, sharding)


def chunk_ahead(chunk, init, init_args, sharding=None, identity=None, runs=None) -> tuple[Compiling, Compiling]:
    """Start compiling `chunk` for the runs ``init(*init_args)`` makes and `init` for `init_args`, both placed by
    `sharding` where given (as a sweep shards its runs over the device mesh) -> (chunk, init); both lowered from their
    kept traces where `identity` is given (``Compiling``). `runs`: those runs' shapes and dtypes where the caller
    knows them (``jax.ShapeDtypeStruct`` leaves), else ``init`` is traced for them."""
    args = init_args if sharding is None else _placed(init_args, sharding)
    if runs is None:
        runs = _runs_of(init, init_args, sharding)
    elif sharding is not None:
        runs = _placed(runs, sharding)
    return (Compiling("chunk", chunk, runs, identity=identity, donate_argnums=(0,)),
            Compiling("init", init, *args, identity=identity))


def runs_shapes(trainer, init_args):
    """The shapes and dtypes of the runs ``trainer.init(*init_args)`` makes (``jax.ShapeDtypeStruct`` leaves), read
    from ``init``'s kept program where there is one (``exports.kept_result``: a warm start traces nothing for them),
    else ``jax.eval_shape``; nothing is computed."""
    kept = exports.kept_result("init", trainer_identity(trainer), init_args)
    return _runs_of(trainer.init, init_args) if kept is None else kept


def compile_ahead(trainer, init_args, eval_key, runs=None) -> Ahead:
    """Start compiling `trainer`'s chunk (first: the longest), its ``init`` for `init_args` and its evaluation for the
    runs ``trainer.init(*init_args)`` makes (`runs`: their shapes where the caller has them, ``runs_shapes``) and a
    key like `eval_key`."""
    runs = runs_shapes(trainer, init_args) if runs is None else runs
    kept = trainer_identity(trainer)
    return Ahead(Compiling("chunk", trainer.chunk, runs, identity=kept, donate_argnums=(0,)),
                 Compiling("init", trainer.init, *init_args, identity=kept),
                 Compiling("evaluate", trainer.evaluate, runs, eval_key, identity=kept))
