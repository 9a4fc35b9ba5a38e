"""exports.py: a program lowered from its kept trace computes what the jitted function computes, bit for bit; a kept
file is read instead of tracing again, a broken one is replaced, and the key tells programs apart."""

import csv
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import exports
from rsprior_jax.drivers import ahead, runner

pytest.importorskip("flatbuffers")


def _fn():
    def f(tree, y):
        a, b = tree["a"], tree["b"]
        return {"sum": jnp.sin(a) @ y, "b": (b * 2, jnp.cumsum(y))}, jnp.max(a)

    return jax.jit(f)


def _args():
    tree = {"a": jnp.arange(12.0).reshape(3, 4), "b": jnp.arange(5, dtype=jnp.int32)}
    return tree, jnp.linspace(0.0, 1.0, 16).reshape(4, 4)


def _shapes(args):
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), args)


def _equal(got, want):
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_a_kept_program_computes_what_jit_computes_and_is_read_back(tmp_path, monkeypatch):
    fn, args = _fn(), _args()
    first = exports.lower("f", fn, _shapes(args), ("id",), folder=str(tmp_path)).compile()
    (kept,) = os.listdir(tmp_path)
    assert kept.startswith("f-") and kept.endswith(".bin")
    _equal(first(*args), fn(*args))

    monkeypatch.setattr(exports, "_export", lambda *_: pytest.fail("traced again although its file is kept"))
    again = exports.lower("f", fn, _shapes(args), ("id",), folder=str(tmp_path)).compile()
    _equal(again(*args), fn(*args))
    assert os.listdir(tmp_path) == [kept]


def test_a_kept_programs_result_shapes_are_eval_shapes(tmp_path):
    fn, args = _fn(), _args()
    assert exports.kept_result("f", ("id",), _shapes(args), folder=str(tmp_path)) is None  # nothing kept yet
    exports.lower("f", fn, _shapes(args), ("id",), folder=str(tmp_path))
    got, want = exports.kept_result("f", ("id",), _shapes(args), folder=str(tmp_path)), jax.eval_shape(fn, *args)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for a, b in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want), strict=True):
        assert (a.shape, a.dtype, a.weak_type) == (b.shape, b.dtype, b.weak_type)
    assert exports.kept_result("f", ("other",), _shapes(args), folder=str(tmp_path)) is None


def test_kept_shapes_are_read_back_the_same_and_a_broken_file_is_made_again(tmp_path):
    fn, args = _fn(), _args()
    made = []

    def make():
        made.append(1)
        return jax.eval_shape(fn, *args)

    first = exports.kept_shapes("s", ("id",), make, folder=str(tmp_path))
    (name,) = os.listdir(tmp_path)
    again = exports.kept_shapes("s", ("id",), make, folder=str(tmp_path))
    assert len(made) == 1 and name.startswith("s-") and name.endswith(".shapes")
    assert jax.tree_util.tree_structure(again) == jax.tree_util.tree_structure(first)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(first), strict=True):
        assert (a.shape, a.dtype, a.weak_type) == (b.shape, b.dtype, b.weak_type)
    exports.kept_shapes("s", ("other",), make, folder=str(tmp_path))
    assert len(made) == 2 and len(os.listdir(tmp_path)) == 2
    (tmp_path / name).write_bytes(b"not kept shapes")
    exports.kept_shapes("s", ("id",), make, folder=str(tmp_path))
    assert len(made) == 3 and os.path.getsize(tmp_path / name) > 20


def test_donated_arguments_stay_donated(tmp_path):
    fn = jax.jit(lambda x, y: (x + y, y * 2), donate_argnums=0)
    x, y = jnp.ones((8, 8)), jnp.arange(64.0).reshape(8, 8)
    compiled = exports.lower("g", fn, _shapes((x, y)), (), donate_argnums=(0,), folder=str(tmp_path)).compile()
    want = fn(jnp.ones((8, 8)), y)
    got = compiled(x, y)
    _equal(got, want)
    assert x.is_deleted() and not y.is_deleted()


def test_a_program_that_cannot_be_exported_is_lowered_as_before(tmp_path):
    fn = jax.jit(lambda x: jax.pure_callback(np.sin, jax.ShapeDtypeStruct(x.shape, x.dtype), x) + 1)
    x = jnp.arange(4.0)
    lowered = exports.lower("cb", fn, _shapes((x,)), (), folder=str(tmp_path))
    np.testing.assert_array_equal(lowered.compile()(x), fn(x))
    assert os.listdir(tmp_path) == []


def test_a_broken_file_is_traced_again_and_replaced(tmp_path):
    fn, args = _fn(), _args()
    exports.lower("f", fn, _shapes(args), ("id",), folder=str(tmp_path))
    (name,) = os.listdir(tmp_path)
    with open(tmp_path / name, "wb") as f:
        f.write(b"not a kept program")
    _equal(exports.lower("f", fn, _shapes(args), ("id",), folder=str(tmp_path)).compile()(*args), fn(*args))
    assert os.listdir(tmp_path) == [name] and os.path.getsize(tmp_path / name) > 100


def test_the_key_tells_programs_apart():
    args = _shapes(_args())
    ident = ("id", b"\x00\x01")
    base = exports.key("f", ident, args)
    assert base == exports.key("f", ident, args)
    other_shape = (args[0], jax.ShapeDtypeStruct((4, 5), jnp.float32))
    other_dtype = (args[0], jax.ShapeDtypeStruct((4, 4), jnp.float16))
    other_tree = ({"a": args[0]["a"], "c": args[0]["b"]}, args[1])
    for other in (exports.key("g", ident, args), exports.key("f", ("id", b"\x00\x02"), args),
                  exports.key("f", ("di", b"\x00\x01"), args), exports.key("f", ident, other_shape),
                  exports.key("f", ident, other_dtype), exports.key("f", ident, other_tree)):
        assert other != base


def test_without_a_compile_cache_programs_lower_as_before(monkeypatch):
    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert exports.directory() is None
        fn, args = _fn(), _args()
        assert exports.lower("f", fn, _shapes(args), ()).as_text() == fn.lower(*args).as_text()
        jax.config.update("jax_compilation_cache_dir", "/some/cache")
        assert exports.directory() == os.path.join("/some/cache", "traced")
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def _files(out):
    got = {}
    for name in ("metrics.csv", "episodes.csv", "eval.json"):
        with open(os.path.join(out, name), "rb") as f:
            got[name] = f.read()
    return got


def test_a_run_from_kept_programs_is_the_run_traced_afresh(tmp_path, monkeypatch):
    config = C.preset("tiny", episodes=10, random_episodes=4, state_update_every=3, chunk_steps=20)
    quiet = dict(progress=False, log=lambda *_: None)
    monkeypatch.setattr(exports, "directory", lambda programs=True: None)
    runner.train(config, C.hypers(), str(tmp_path / "plain"), seed=5, **quiet)
    store = tmp_path / "traced"
    monkeypatch.setattr(exports, "directory", lambda programs=True: str(store))
    runner.train(config, C.hypers(), str(tmp_path / "exported"), seed=5, **quiet)
    assert sorted(n.split("-")[0] for n in os.listdir(store)) == ["chunk", "evaluate", "init"]
    monkeypatch.setattr(exports, "_export", lambda *_: pytest.fail("traced again although its files are kept"))
    # the memory check and the chunk's shapes read the runs' shapes from init's kept program: init is not traced
    monkeypatch.setattr(ahead, "_runs_of", lambda *_: pytest.fail("init traced although its program is kept"))
    runner.train(config, C.hypers(), str(tmp_path / "kept"), seed=5, **quiet)
    plain = _files(tmp_path / "plain")
    assert _files(tmp_path / "exported") == plain
    assert _files(tmp_path / "kept") == plain


def test_a_sweep_from_kept_programs_is_the_sweep_traced_afresh(tmp_path, monkeypatch):
    from rsprior_jax.drivers import sweep

    config = C.preset("tiny", episodes=6, random_episodes=4, representation="true_pose")  # a small program: quick
    plan = sweep.Sweep(config, {k: float(v) for k, v in C.hypers().items()}, {"w_causality": [5.0, 15.0]}, 1)
    quiet = dict(progress=False, log=lambda *_: None)

    def outcome(name):
        with open(tmp_path / name / "results.csv") as f:
            return [{k: row[k] for k in ("success_rate", "crash_ratio", "mean_return", "return_auc", "episodes")}
                    for row in csv.DictReader(f)]

    monkeypatch.setattr(exports, "directory", lambda programs=True: None)
    sweep.run_sweep(plan, str(tmp_path / "plain"), **quiet)
    store = tmp_path / "traced"
    monkeypatch.setattr(exports, "directory", lambda programs=True: str(store))
    sweep.run_sweep(plan, str(tmp_path / "exported"), **quiet)
    assert sorted(n.split("-")[0] for n in os.listdir(store)) == ["chunk", "init", "one_run"]
    monkeypatch.setattr(exports, "_export", lambda *_: pytest.fail("traced again although its files are kept"))
    from rsprior_jax.drivers import memory  # one run's state (the chunk size, the chunk's shapes) read, not traced
    monkeypatch.setattr(memory, "state_shapes", lambda *_: pytest.fail("one run's state traced although it is kept"))
    sweep.run_sweep(plan, str(tmp_path / "kept"), **quiet)
    assert outcome("exported") == outcome("plain") and outcome("kept") == outcome("plain")
    assert len(outcome("plain")) == 2


def test_the_probe_set_is_kept_on_disk_and_read_back_the_same(tmp_path, monkeypatch):
    """The arena's probe set, explored once, is read back from its file by a later process (here: with the in-process
    cache cleared) with the same arrays and dtypes; another arena or key has another file; a broken file is explored
    again and replaced."""
    from rsprior_jax import envs, probe

    folder = tmp_path / "traced"
    monkeypatch.setattr(exports, "directory", lambda programs=True: str(folder))
    explore, explored = probe._explore, []
    monkeypatch.setattr(probe, "_explore", lambda *a: explored.append(a) or explore(*a))
    tiny = dict(n_beams=40, max_steps=60)
    probe._CACHE.clear()
    first = probe.probe_dataset(envs.make("env1", **tiny), 64)
    files = sorted(folder.glob("probe-*.npz"))
    assert len(explored) == 1 and len(files) == 1
    probe._CACHE.clear()
    again = probe.probe_dataset(envs.make("env1", **tiny), 64)
    assert len(explored) == 1  # read, not explored
    assert set(again) == set(first)
    for k in first:
        assert again[k].dtype == first[k].dtype
        np.testing.assert_array_equal(again[k], first[k])
    probe.probe_dataset(envs.make("env2", **tiny), 64)
    probe.probe_dataset(envs.make("env1", **tiny), 64, key=jax.random.PRNGKey(1))
    assert len(explored) == 3 and len(list(folder.glob("probe-*.npz"))) == 3
    files[0].write_bytes(b"not an npz file")
    probe._CACHE.clear()
    fresh = probe.probe_dataset(envs.make("env1", **tiny), 64)
    assert len(explored) == 4
    np.testing.assert_array_equal(fresh["camera"], first["camera"])
    with np.load(files[0]) as kept:
        np.testing.assert_array_equal(kept["truth"], first["truth"])


def test_kept_arrays_need_no_program_serialisation(tmp_path, monkeypatch):
    """Without ``flatbuffers`` (what kept programs need) programs are not kept, but arrays still are: they are NumPy's
    own files."""
    import sys

    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setitem(sys.modules, "flatbuffers", None)  # its import now fails
    try:
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        assert exports.directory() is None
        assert exports.directory(programs=False) == os.path.join(str(tmp_path), "traced")
        made = []
        make = lambda: made.append(1) or {"x": np.arange(3, dtype=np.int16)}
        first = exports.kept_arrays("a", ("id",), make)
        again = exports.kept_arrays("a", ("id",), make)
        assert len(made) == 1 and len(list((tmp_path / "traced").glob("a-*.npz"))) == 1
        np.testing.assert_array_equal(again["x"], first["x"])
        assert again["x"].dtype == np.int16
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
