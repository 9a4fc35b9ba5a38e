"""The command line as a user runs it (subprocesses, in a temporary working folder: no runs/ left behind)."""

import os
import subprocess
import sys

import pytest



def _cli(*args, cwd, timeout=600):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "rsprior_jax", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_train_tiny_writes_run_folder(tmp_path):
    out = tmp_path / "run"
    r = _cli("train", "--env", "env3", "--preset", "tiny", "--episodes", "6", "--seeds", "1", "--out", str(out),
             "--no-progress", "--set", "random_episodes=2", "state_update_every=2", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "greedy eval" in r.stdout
    for name in ("config.json", "metrics.csv", "episodes.csv", "eval.json", "curves.png"):
        assert (out / name).exists()
    again = _cli("train", "--env", "env3", "--preset", "tiny", "--out", str(out), "--no-progress", cwd=tmp_path)
    assert again.returncode == 1
    assert "not empty" in again.stderr and "Traceback" not in again.stderr


@pytest.mark.parametrize("args, needle", [
    (("train", "--env", "env9"), "unknown env 'env9'"),
    (("train", "--env", "missing.xml"), "does not exist"),
    (("train", "--preset", "tiny", "--set", "state_dim=0"), "state_dim=0"),
    (("train", "--preset", "tiny", "--hyper", "eps=2"), "eps"),
    (("train", "--preset", "tiny", "--set", "bogus=1"), "unknown config option"),
    (("train", "--preset", "huge"), "unknown preset"),
    (("train", "--preset", "tiny", "--env-set", "n_beams=0"), "n_beams=0"),
    (("train", "--preset", "tiny", "--hyper", "w_causality=-1"), "w_causality=-1"),
    (("train", "--preset", "tiny", "--set", "batch_size=100000"), "replay capacity"),
    (("train", "--preset", "tiny", "--set", "num_envs=0"), "num_envs=0"),
])
def test_bad_input_is_one_sentence(args, needle, tmp_path):
    r = _cli(*args, cwd=tmp_path, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert needle in r.stderr
    assert "Traceback" not in r.stderr
    assert os.listdir(tmp_path) == []  # no runs/ folder


def test_unknown_option_exits_nonzero(tmp_path):
    r = _cli("train", "--frobnicate", cwd=tmp_path, timeout=60)
    assert r.returncode == 2 and "unrecognized arguments" in r.stderr


def test_malformed_arena_on_the_cli(tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'</worldbody></mujoco>")
    r = _cli("train", "--env", str(bad), "--preset", "tiny", cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and str(bad) in r.stderr and "Traceback" not in r.stderr
    assert os.listdir(tmp_path) == ["broken.xml"]


_FINISH = r'''
import atexit, sys, threading, time
from rsprior_jax.__main__ import finish
out = sys.argv[1]
atexit.register(lambda: open(out + ".atexit", "w").write("ran"))
def late():
    time.sleep(0.3)
    open(out + ".thread", "w").write("ran")
threading.Thread(target=late).start()  # not a daemon: the interpreter would join it, and so does finish
from concurrent.futures import ThreadPoolExecutor
pool = ThreadPoolExecutor(2)
pool.submit(lambda: None).result()  # an idle worker, which ends only when the pools are told to stop
print("unterminated line", end="")
sys.stderr.write("to stderr")
finish({code})
'''


@pytest.mark.parametrize("code, status", [(0, 0), (None, 0), (3, 3), ("a message", 1)])
def test_finish_ends_the_process_as_the_interpreter_would(tmp_path, code, status):
    """``finish`` (the commands' end, without the interpreter's teardown) keeps what the interpreter's exit does: the
    threads that are not daemons are joined (an idle pool's workers told to stop, not waited on forever), the exit
    handlers run, buffered output is flushed, and the status is ``sys.exit``'s for the same value."""
    mark = str(tmp_path / "mark")
    r = subprocess.run([sys.executable, "-c", _FINISH.format(code=repr(code)), mark], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == status
    assert r.stdout == "unterminated line"
    assert r.stderr.startswith("to stderr") and (code != "a message" or r.stderr.endswith("a message\n"))
    assert open(mark + ".thread").read() == "ran" and open(mark + ".atexit").read() == "ran"
