"""Bad input never costs data and always gets one sentence (README "Failure modes").

Every command runs as a user runs it (a subprocess, in a temporary working folder, so no
``runs/`` folder is left anywhere); each refusal must come before anything compiles, so
these are quick. Exit status: 2 for bad input, 1 for a refused folder.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from envcases import WAFFLE_XML
from rsprior_jax import config as C
from rsprior_jax import policy
from rsprior_jax.drivers import runner, sweep

# Every program cached, the many small ones of the probe set included: a command then starts in seconds.
FAST_START = {"JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}


def _cli(*args, cwd, module="rsprior_jax", timeout=300):
    env = dict(os.environ, PYTHONUNBUFFERED="1", **FAST_START)  # the suite's compile cache: tests/conftest.py
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def _refused(r, status, *needles):
    """One sentence on stderr with each needle, exit status `status`, no traceback."""
    assert r.returncode == status, (r.returncode, r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    errors = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, r.stderr[-3000:]
    for needle in needles:
        assert needle in errors[0], errors[0]
    return errors[0]


def _snapshot(folder) -> dict:
    """{relative path: sha256} of every file under `folder`, and every folder as None."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for d in dirs:
            out[os.path.relpath(os.path.join(root, d), folder)] = None
        for f in files:
            path = os.path.join(root, f)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A resumable tiny run: 2 chunks done, checkpointed, metrics.csv written."""
    out = str(tmp_path_factory.mktemp("bad_input") / "run")
    cfg = C.preset("tiny", num_seeds=1, episodes=40)
    summary = runner.train(cfg, C.hypers(), out, progress=False, max_chunks=2, log=lambda *_: None)
    assert summary == {"stopped": True, "chunk": 2}
    return out


def _copy(run_dir, tmp_path, name="run"):
    dest = tmp_path / name
    shutil.copytree(run_dir, dest)
    return dest


# --- the folder: validated before anything is deleted; a failed start leaves nothing ---------------------------


def test_overwrite_checks_everything_before_deleting_the_run(run_dir, tmp_path):
    dest = _copy(run_dir, tmp_path)
    (dest / "notes.txt").write_text("mine")
    before = _snapshot(dest)
    r = _cli("train", "--env", "missing.xml", "--preset", "tiny", "--out", str(dest), "--overwrite", cwd=tmp_path)
    _refused(r, 2, "missing.xml", "does not exist")
    assert _snapshot(dest) == before  # nothing deleted


def test_overwrite_replaces_only_a_run_folder(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    r = _cli("train", "--preset", "tiny", "--out", str(mine), "--overwrite", cwd=tmp_path)
    _refused(r, 1, "holds no run")
    assert (mine / "thesis.tex").read_text() == "years of work"
    assert os.listdir(mine) == ["thesis.tex"]


def _arena(tmp_path, kind):
    path = tmp_path / f"{kind}.xml"
    if kind == "malformed":
        path.write_text("<mujoco><worldbody><geom type='box'</worldbody></mujoco>")
    elif kind == "no_sites":
        path.write_text(f"""<mujoco model="no_sites">
  <include file="{WAFFLE_XML}"/>
  <option timestep="0.05" integrator="implicitfast" gravity="0 0 0"><flag contact="disable"/></option>
  <worldbody>
    <geom name="wall_east" type="box" pos="1.55 0 0.25" size="0.05 1.55 0.25" group="0" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>""")
    return path


@pytest.mark.parametrize("kind, needle", [("missing", "does not exist"), ("malformed", "malformed.xml"),
                                          ("no_sites", "no site named")])
def test_a_failed_start_leaves_no_folder(tmp_path, kind, needle):
    arena = _arena(tmp_path, kind)
    empty = tmp_path / "empty"
    empty.mkdir()
    for out in (tmp_path / "new", empty):
        r = _cli("train", "--env", str(arena), "--preset", "tiny", "--out", str(out), cwd=tmp_path)
        _refused(r, 2, needle)
    assert not (tmp_path / "new").exists()
    assert os.listdir(empty) == []
    assert sorted(os.listdir(tmp_path)) == sorted(["empty"] + ([arena.name] if kind != "missing" else []))


def test_out_that_is_a_file_is_refused(tmp_path):
    target = tmp_path / "results.txt"
    target.write_text("keep me")
    for module, args in (("rsprior_jax", ("train", "--preset", "tiny")),
                         ("rsprior_jax.sweep", ("--preset", "tiny", "--grid", "w_causality=1,2"))):
        r = _cli(*args, "--out", str(target), module=module, cwd=tmp_path)
        _refused(r, 1, "is a file")
        assert target.read_text() == "keep me"


def test_sweep_overwrite_replaces_only_a_sweep_folder(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "data.csv").write_text("1,2")
    r = _cli("--preset", "tiny", "--grid", "w_causality=1,2", "--out", str(mine), "--overwrite",
             module="rsprior_jax.sweep", cwd=tmp_path)
    _refused(r, 1, "holds no sweep")
    assert os.listdir(mine) == ["data.csv"]


# --- memory: refused from the state's shapes, before compiling or touching the disk -----------------------------


def test_too_many_seeds_are_refused_at_once(tmp_path):
    t0 = time.perf_counter()
    r = _cli("train", "--preset", "tiny", "--seeds", "1000000", "--no-progress", cwd=tmp_path)
    line = _refused(r, 2, "1000000 seeds", "GiB", "offers", "at most")
    assert time.perf_counter() - t0 < 120, line  # no compile: the size comes from jax.eval_shape
    assert os.listdir(tmp_path) == []  # no runs/ folder, no config.json


def test_memory_check_names_size_and_limit():
    from rsprior_jax.drivers import memory
    from rsprior_jax.train import make_train

    trainer = make_train(C.preset("tiny", num_seeds=3))
    need = memory.state_bytes(trainer, 3)
    assert need == 3 * memory.state_bytes(trainer, 1)
    assert memory.check_fits(trainer, budget=int(need * memory.MEMORY_FACTOR) + 1) == need
    with pytest.raises(ValueError, match=r"3 seeds need about .* offers .*; use at most 2 seeds"):
        memory.check_fits(trainer, budget=int(need * memory.MEMORY_FACTOR * 2 / 3) + 1)
    shapes = memory.state_shapes(trainer, 3)  # the shapes a caller already has (a kept init's) give the same check
    assert memory.check_fits(trainer, budget=int(need * memory.MEMORY_FACTOR) + 1, shapes=shapes) == need
    with pytest.raises(ValueError, match=r"use at most 2 seeds"):
        memory.check_fits(trainer, budget=int(need * memory.MEMORY_FACTOR * 2 / 3) + 1, shapes=shapes)


# --- typed parsing of every setting ------------------------------------------------------------------------------


@pytest.mark.parametrize("args, needles", [
    (("--set", "cache_features=maybe"), ("cache_features='maybe'", "true or false")),
    (("--set", "buffer_capacity=abc"), ("buffer_capacity='abc'", "an integer")),
    (("--set", "q_hidden=a,b"), ("q_hidden='a,b'", "integers like 64,64")),
    (("--hyper", "w_causality=inf"), ("w_causality=inf", "finite")),
])
def test_a_value_of_the_wrong_type_is_one_sentence(tmp_path, args, needles):
    r = _cli("train", "--preset", "tiny", *args, cwd=tmp_path)
    _refused(r, 2, *needles)
    assert os.listdir(tmp_path) == []


# --- a damaged run folder: one sentence naming the file, the folder untouched -----------------------------------


def _truncate(path):
    os.truncate(path, os.path.getsize(path) // 2)


def _damage(dest, kind):
    if kind == "truncated config.json":
        _truncate(dest / "config.json")
        return "config.json"
    if kind == "unknown config key":
        payload = json.loads((dest / "config.json").read_text())
        payload["config"]["turbo"] = True
        (dest / "config.json").write_text(json.dumps(payload))
        return "turbo"
    if kind == "truncated checkpoint":
        step = max(int(d) for d in os.listdir(dest / "checkpoints") if d.isdigit())
        files = [os.path.join(root, f) for root, _, fs in os.walk(dest / "checkpoints" / str(step)) for f in fs]
        _truncate(max(files, key=os.path.getsize))  # the largest array file
        return f"checkpoints/{step}"
    if kind == "metrics.csv missing":
        os.remove(dest / "metrics.csv")
        return "metrics.csv"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["truncated config.json", "unknown config key", "truncated checkpoint",
                                  "metrics.csv missing"])
def test_resume_of_a_damaged_run_is_one_sentence_and_touches_nothing(run_dir, tmp_path, kind):
    dest = _copy(run_dir, tmp_path)
    needle = _damage(dest, kind)
    before = _snapshot(dest)
    r = _cli("train", "--resume", str(dest), "--no-progress", cwd=tmp_path)
    _refused(r, 2, needle)
    assert _snapshot(dest) == before


@pytest.mark.parametrize("command", ["analyze", "export"])
def test_analyze_and_export_of_a_truncated_checkpoint(run_dir, tmp_path, command):
    dest = _copy(run_dir, tmp_path)
    needle = _damage(dest, "truncated checkpoint")
    before = _snapshot(dest)
    if command == "analyze":
        r = _cli(str(dest), "--episodes", "2", module="rsprior_jax.analyze", cwd=tmp_path)
    else:
        r = _cli("export", str(dest), str(tmp_path / "policy.npz"), cwd=tmp_path)
    _refused(r, 2, needle, "cannot be restored")
    assert _snapshot(dest) == before
    assert not (tmp_path / "policy.npz").exists()


class _Reporting:
    """A stand-in checkpoint manager: its restore reports out of band (as late reads do), then fails or not."""

    def __init__(self, fail):
        self.fail = fail

    def restore(self, step, args):
        sys.unraisablehook(type("Report", (), {"exc_value": RuntimeError("Event loop is closed")})())
        if self.fail:
            raise ValueError("OUT_OF_RANGE: byte range is not valid")
        return {"step": step}


def test_a_restore_holds_out_of_band_reports_and_drops_them_only_if_it_fails(monkeypatch):
    from rsprior_jax import rundir

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    assert rundir.restore_checkpoint(_Reporting(fail=False), 3, None, "ckpt") == {"step": 3}
    assert len(seen) == 1 and sys.unraisablehook == seen.append  # passed on; the hook given back
    with pytest.raises(rundir.RunFolderError, match="ckpt/3 cannot be restored"):
        rundir.restore_checkpoint(_Reporting(fail=True), 3, None, "ckpt")
    sys.unraisablehook(type("Report", (), {"exc_value": RuntimeError("late")})())
    assert len(seen) == 1  # after a failed restore, its reports and those of its late reads are dropped
    sys.unraisablehook.__self__.drop_until = time.monotonic()  # ... for LATE_S seconds, then reports pass on again
    sys.unraisablehook(type("Report", (), {"exc_value": RuntimeError("much later")})())
    assert str(seen[-1].exc_value) == "much later"


# --- sweep grid, policy files, import noise ----------------------------------------------------------------------


@pytest.mark.parametrize("text", ["w_causality=1,1", "w_causality=5,1,5.0", "lr_q=1e-3,0.001"])
def test_sweep_grid_refuses_a_repeated_value(text):
    with pytest.raises(ValueError, match=r"repeats the value"):
        sweep.parse_grid(text)
    assert sweep.parse_grid("w_causality=1,2") == {"w_causality": [1.0, 2.0]}


def test_sweep_cli_refuses_a_repeated_value(tmp_path):
    r = _cli("--preset", "tiny", "--grid", "w_causality=1,1", "--out", str(tmp_path / "sw"),
             module="rsprior_jax.sweep", cwd=tmp_path)
    _refused(r, 2, "w_causality", "repeats the value 1")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("content", [np.random.default_rng(0).bytes(4096), b"just some notes\n", b"",
                                     b"PK\x03\x04 truncated zip"])
def test_policy_load_of_a_foreign_file(tmp_path, content):
    path = tmp_path / "policy.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError) as e:
        policy.load(str(path))
    assert str(e.value) == f"{str(path)!r} is not a policy file (an .npz written by `python -m rsprior_jax export`)."


def test_a_foreign_npz_is_not_a_policy_file(tmp_path):
    path = tmp_path / "arrays.npz"
    np.savez(path, **{"config.json": np.array(json.dumps([1, 2])), "w": np.zeros(3)})
    with pytest.raises(ValueError, match="is not a policy file"):
        policy.load(str(path))


def test_no_optional_backend_noise(tmp_path):
    r = _cli("envs", cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr
    from rsprior_jax import envs
    assert r.stdout.split() == list(envs.names())
    for stream in (r.stdout, r.stderr):
        assert "Failed to import" not in stream and "warp" not in stream.lower(), stream
    # The module itself still imports as it would (the filter wraps its loader, nothing else).
    code = "import rsprior_jax; import mujoco.mjx.warp as w; print('WARP_INSTALLED', w.WARP_INSTALLED)"
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "WARP_INSTALLED False", (r.stdout, r.stderr)


def test_default_env_does_not_import_mjx(tmp_path):
    """The drivers and the default env (kinematic physics, box ray cast) never call MJX, so its imports (trimesh,
    networkx, scipy: about 1 s of a process's start on the CPU) are left to the "mjx" backends."""
    code = (
        "import sys; import rsprior_jax.drivers.runner, rsprior_jax.sweep; from rsprior_jax import envs; "
        "envs.make('env1'); print('loaded', 'mujoco.mjx' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.split()[-2:] == ["loaded", "False"], (r.stdout, r.stderr)
    code = (
        "import sys; from rsprior_jax import envs; "
        "envs.make('env1', raycast='mjx'); print('mujoco.mjx' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.split()[-1] == "True", (r.stdout, r.stderr)


# --- a stop while compiling -------------------------------------------------------------------------------------


def test_sigint_while_compiling_exits_cleanly_with_one_line(tmp_path):
    """The signal comes as the trainer compiles (config.json is written just before, with a cold
    compile cache): no traceback, no crash at exit, one line; either nothing was trained and the
    new folder is gone (130), or the first chunk is checkpointed (0)."""
    import signal

    out = tmp_path / "run"
    env = dict(os.environ, PYTHONUNBUFFERED="1", RSPRIOR_JAX_CACHE=str(tmp_path / "cold_cache"))
    proc = subprocess.Popen([sys.executable, "-m", "rsprior_jax", "train", "--preset", "tiny", "--seeds", "1",
                             "--episodes", "400", "--out", str(out), "--no-progress"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.time() + 240
    while not (out / "config.json").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert (out / "config.json").exists(), proc.communicate()[1][-3000:]
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=240)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr[-3000:]
    assert proc.returncode in (0, 130), (proc.returncode, stderr[-3000:])
    said = [line for line in (stdout + stderr).splitlines() if "stopped" in line]
    assert len(said) == 1, stdout + stderr
    if proc.returncode == 130:
        assert "before training began" in said[0] and not out.exists()
    else:
        assert "stopped at chunk 1 (signal 2)" in said[0] and (out / "checkpoints" / "1").is_dir()
