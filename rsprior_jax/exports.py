"""Traced programs kept on disk beside the compile cache (``jax.export``), so that a warm start neither traces nor
lowers them again.

With the persistent compile cache warm, a start of the default preset with 10 seeds still spent most of its time
before the first chunk in Python: tracing and lowering the chunk (8.5 s and 1.7 s on this CPU), the evaluation and
``init`` (BENCHMARKS.md, the section on traced programs kept on disk). ``train`` keeps its chunk, ``init`` and
evaluation this way, a sweep its chunk and ``init`` (``drivers.ahead``). ``lower`` exports a jitted program once
(StableHLO with its argument and result shapes), writes it to ``<compile cache>/traced/`` under a key of everything
the trace depends on, and lowers ``jax.jit`` of the exported call instead of the function; a later process with the
same key reads the file and lowers that call again, which takes a fraction of a second. Both processes compile the
same module, so the compile cache serves the second, and the executable is the one the first one ran.

The key: the program's name, what the caller says it was built from (``identity``: the config and the arena's
compiled model), every source file of this package, the versions of the libraries that trace it, the backend and its
devices, JAX's configuration, and the arguments' shapes, dtypes, shardings and tree. A file that cannot be read
(truncated, another JAX's format) is traced again and replaced; files are written whole (a temporary file renamed).
Without a compile cache, or without ``flatbuffers`` (JAX's serialisation), and for a program that cannot be exported
(a host callback), programs are lowered as before. ``kept_arrays`` keeps arrays this package computes as constants (the
arena's probe set) the same way, as ``.npz`` files under the same kind of key, and ``kept_shapes`` a traced result's
shapes (one sweep run's state).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import pickle
import tempfile
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

_LIBRARIES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "numpy")
# JAX options that do not change a trace (logging, the caches themselves), left out of the key
_NOT_TRACED = ("jax_log", "jax_explain", "jax_compilation_cache", "jax_persistent_cache", "jax_raise_persistent",
               "jax_debug_log", "jax_logging", "jax_pprint", "jax_dump", "jax_include_debug")
_FORMAT = 1  # of the files written here: (serialized Exported, result tree) pickled


def directory(programs: bool = True) -> str | None:
    """Where kept programs (and, with `programs` False, kept arrays) live: ``traced/`` in JAX's compile cache
    folder, or None (no compile cache; for programs also without their serialisation)."""
    cache = jax.config.jax_compilation_cache_dir
    if not cache:
        return None
    if programs:
        try:
            import flatbuffers  # noqa: F401  (what jax.export's serialisation needs)
        except ImportError:
            return None
    return os.path.join(cache, "traced")


@functools.lru_cache(maxsize=1)
def _environment() -> bytes:
    """The package's source files and the libraries' versions, as one digest (read once per process)."""
    h = hashlib.sha256(f"format {_FORMAT}".encode())
    root = os.path.dirname(os.path.abspath(__file__))
    for folder, dirs, files in sorted(os.walk(root)):
        dirs.sort()
        for name in sorted(f for f in files if f.endswith(".py")):
            path = os.path.join(folder, name)
            h.update(os.path.relpath(path, root).encode())
            with open(path, "rb") as f:
                h.update(f.read())
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib} {importlib.metadata.version(lib)}".encode())
        except importlib.metadata.PackageNotFoundError:
            h.update(f"{lib} absent".encode())
    return h.digest()


def _devices() -> str:
    return repr([(d.platform, d.device_kind, d.id) for d in jax.devices()])


def key(name: str, identity: tuple, args: tuple) -> str:
    """The file name of program `name` built from `identity` (bytes and strings) for `args`."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    h = hashlib.sha256(_environment())
    h.update(_devices().encode())
    options = sorted((k, repr(v)) for k, v in jax.config.values.items() if not k.startswith(_NOT_TRACED))
    h.update(repr(options).encode())  # as they are now: a process may change them between programs
    for part in (name, *identity):
        h.update(part if isinstance(part, bytes) else repr(part).encode())
        h.update(b"\0")
    h.update(repr(tree).encode())
    for x in leaves:
        h.update(repr((tuple(x.shape), str(x.dtype), getattr(x, "sharding", None))).encode())
    return f"{name}-{h.hexdigest()[:40]}.bin"


def _shapes(args):
    return jax.tree_util.tree_map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)), args)


def _read(path: str):
    """(Exported, result tree) from `path`, or None where it is absent or cannot be read."""
    try:
        with open(path, "rb") as f:
            blob, out_tree = pickle.load(f)
        return jax.export.deserialize(bytearray(blob)), out_tree
    except Exception:  # absent, or a partial or foreign file: traced (again) and written
        return None


def _write(path: str, exported, out_tree) -> None:
    _write_with(path, lambda f: pickle.dump((bytes(exported.serialize()), out_tree), f))


def _write_with(path: str, dump: Callable) -> None:
    """`dump(file)` into a temporary file beside `path`, renamed to `path` once whole."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as f:
            dump(f)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def model_bytes(model) -> bytes:
    """A MuJoCo model's compiled form (MJB), which holds every file it was built from."""
    import mujoco

    mjb = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, mjb)
    return mjb.tobytes()


def _kept(name: str, identity: tuple, suffix: str, make: Callable[[], Any], read: Callable[[str], Any],
          dump: Callable[[Any, Any], None], folder: str | None) -> Any:
    """``make()`` kept in a file of `folder` (default ``directory(programs=False)``) named by ``key`` (no arguments)
    with `suffix`: ``read(path)`` when it is there, else made and written there first (``dump(value, file)``);
    without a folder, made. A file that cannot be read is made again and replaced."""
    folder = directory(programs=False) if folder is None else folder
    if folder is None:
        return make()
    path = os.path.join(folder, key(name, identity, ())[:-len(".bin")] + suffix)
    try:
        return read(path)
    except Exception:  # absent, or a partial or foreign file: made (again) and written
        pass
    value = make()
    try:
        _write_with(path, lambda f: dump(value, f))
    except OSError:  # a cache folder that cannot be written
        pass
    return value


def kept_arrays(name: str, identity: tuple, make: Callable[[], dict], folder: str | None = None) -> dict:
    """``make()``, a dict of NumPy arrays computed by this package (a constant of `identity`, as the probe set of an
    arena is), kept beside the programs under the same key (``key``, no arguments): read from `folder` (default
    ``directory(programs=False)``: NumPy's own files, so no serialisation library is needed) when it is there, else
    made and written there first; without a folder, made. A file that cannot be read is made again and replaced."""

    def read(path):
        with np.load(path) as kept:
            return {k: kept[k] for k in kept.files}

    return _kept(name, identity, ".npz", make, read, lambda arrays, f: np.savez(f, **arrays), folder)


def kept_shapes(name: str, identity: tuple, make: Callable[[], Any], folder: str | None = None) -> Any:
    """``make()``, a tree of ``jax.ShapeDtypeStruct`` leaves this package traces (``jax.eval_shape`` of a program of
    `identity`), kept beside the programs under the same kind of key (``key``, no arguments; a ``.shapes`` file of the
    tree and each leaf's shape, dtype and weak type, pickled): read from `folder` (default
    ``directory(programs=False)``) when it is there, else made and written there first; without a folder, made. A file
    that cannot be read is made again and replaced. Shardings are not kept: `make` must give leaves without them."""

    def read(path):
        with open(path, "rb") as f:
            tree, leaves = pickle.load(f)
        return jax.tree_util.tree_unflatten(
            tree, [jax.ShapeDtypeStruct(shape, jnp.dtype(dtype), weak_type=weak) for shape, dtype, weak in leaves])

    def dump(shapes, f):
        leaves, tree = jax.tree_util.tree_flatten(shapes)
        pickle.dump((tree, [(tuple(x.shape), str(x.dtype), bool(x.weak_type)) for x in leaves]), f)

    def made():
        shapes = make()
        if any(getattr(x, "sharding", None) is not None for x in jax.tree_util.tree_leaves(shapes)):
            raise ValueError(f"kept shapes {name!r} must have no shardings.")
        return shapes

    return _kept(name, identity, ".shapes", made, read, dump, folder)


def _export(fn: Callable, args: tuple):
    """`fn` (jitted) exported for `args` with flat arguments and results -> (Exported, result tree)."""
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    box = []

    def flat(*xs):
        out_leaves, out_tree = jax.tree_util.tree_flatten(fn(*jax.tree_util.tree_unflatten(in_tree, xs)))
        box.append(out_tree)
        return out_leaves

    exported = jax.export.export(jax.jit(flat))(*leaves)
    return exported, box[0]


def kept_result(name: str, identity: tuple, args: tuple, folder: str | None = None) -> Any | None:
    """The result of the program ``lower`` keeps as `name` for `args` (arrays or ``jax.ShapeDtypeStruct`` trees), as a
    tree of ``jax.ShapeDtypeStruct`` leaves, read from its kept file (no trace), or None where none is kept (or
    readable). It is what ``jax.eval_shape`` of the program gives for `args`."""
    folder = directory() if folder is None else folder
    if folder is None:
        return None
    kept = _read(os.path.join(folder, key(name, identity, _shapes(args))))
    if kept is None:
        return None
    exported, out_tree = kept
    leaves = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in exported.out_avals]
    return jax.tree_util.tree_unflatten(out_tree, leaves)


def lower(name: str, fn: Callable, args: tuple, identity: tuple, donate_argnums: tuple = (),
          folder: str | None = None) -> Any:
    """``fn.lower(*args)`` (`fn` jitted, `args` arrays or ``jax.ShapeDtypeStruct`` trees) by way of a kept program:
    read from `folder` (default ``directory()``) when its key is there, else exported and written there first. The
    lowered program is called like ``fn``: the same argument and result trees, `donate_argnums` donated."""
    folder = directory() if folder is None else folder
    if folder is None:
        return fn.lower(*args)
    args = _shapes(args)
    path = os.path.join(folder, key(name, identity, args))
    kept = _read(path)
    if kept is None:
        try:
            kept = _export(fn, args)
        except Exception:  # not exportable (a host callback, say): lowered as before, where a real error shows
            return fn.lower(*args)
        try:
            _write(path, *kept)
        except OSError:  # a cache folder that cannot be written: this process still lowers from the trace
            pass
    exported, out_tree = kept

    def call(*a):
        return jax.tree_util.tree_unflatten(out_tree, exported.call(*jax.tree_util.tree_leaves(a)))

    call.__name__ = call.__qualname__ = name
    return jax.jit(call, donate_argnums=donate_argnums).lower(*args)
