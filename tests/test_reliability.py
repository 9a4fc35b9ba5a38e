"""Failure modes: non-finite losses, bad run folders, interruption by a signal."""

import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax.drivers import runner


def test_non_finite_loss_stops_with_a_clear_message(tmp_path):
    cfg = C.preset("tiny", episodes=6, random_episodes=2, state_update_every=2, chunk_steps=10)
    out = tmp_path / "nan"
    with pytest.raises(runner.TrainingError, match=r"non-finite in chunk \d+.*last good checkpoint"):
        runner.train(cfg, C.hypers(lr_q=1e38), str(out), progress=False)
    assert (out / "metrics.csv").exists()  # what was logged so far is kept


def test_non_finite_parameters_are_named():
    """One compiled check for all leaves: a NaN anywhere in either net's parameters names that net."""
    import types

    import jax.numpy as jnp

    metrics = {"td_loss_sum": np.zeros(2), "prior_terms": {"total": np.zeros(2)}}
    finite = {"dense": {"kernel": jnp.ones((2, 3, 4)), "bias": jnp.zeros((2, 4))}}
    runs = types.SimpleNamespace(q_params=finite, s_params={"conv": {"kernel": jnp.ones((2, 5))}})
    assert runner._check_finite(3, metrics, runs) is None
    broken = {"conv": {"kernel": jnp.ones((2, 5)).at[1, 2].set(jnp.nan)}}
    message = runner._check_finite(3, metrics, types.SimpleNamespace(q_params=finite, s_params=broken))
    assert message == "parameters s_params became non-finite in chunk 3"
    message = runner._check_finite(4, metrics, types.SimpleNamespace(q_params=broken, s_params=finite))
    assert message == "parameters q_params became non-finite in chunk 4"


def test_unwritable_run_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(runner.TrainingError, match="not writable"):
        runner.train(C.preset("tiny"), C.hypers(), str(blocker / "run"), progress=False)


def test_resume_needs_a_run(tmp_path):
    with pytest.raises(runner.TrainingError, match="cannot resume"):
        runner.train(None, None, str(tmp_path), resume=True, progress=False)


def _final_state(out):
    """The leaves of the run's last checkpoint (the whole training state: parameters, optimisers, replay, env)."""
    import orbax.checkpoint as ocp

    step = max(int(d) for d in os.listdir(out / "checkpoints") if d.isdigit())
    tree = ocp.StandardCheckpointer().restore(os.path.abspath(out / "checkpoints" / str(step) / "default"))
    return step, jax.tree_util.tree_leaves_with_path(tree)


def test_a_run_stopped_by_sigint_and_resumed_equals_an_uninterrupted_one(tmp_path):
    """A real SIGINT mid-run (a subprocess), then ``--resume``: metrics.csv, episodes.csv,
    eval.json and the final parameters are bit-identical to a run that was never stopped."""
    args = ["--preset", "tiny", "--seeds", "1", "--no-progress", "--set", "chunk_steps=5"]
    # Every program cached (the probe set's many small ones too): each command starts in seconds.
    env = dict(os.environ, PYTHONUNBUFFERED="1",  # the suite's compile cache: tests/conftest.py
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    cli = [sys.executable, "-m", "rsprior_jax", "train"]
    whole, out = tmp_path / "whole", tmp_path / "stopped"
    start = lambda folder: subprocess.Popen(cli + args + ["--out", str(folder)], cwd=tmp_path, stdout=subprocess.PIPE,
                                            stderr=subprocess.PIPE, text=True, env=env)
    reference, proc = start(whole), start(out)  # side by side: the start-up costs overlap
    deadline = time.time() + 300
    while not (out / "metrics.csv").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.02)
    assert (out / "metrics.csv").exists(), proc.communicate()[1][-2000:]
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-2000:]
    assert "(signal 2); continue with --resume" in stdout and "Traceback" not in stderr
    done = max(int(d) for d in os.listdir(out / "checkpoints") if d.isdigit())
    assert not (out / "eval.json").exists()
    _, stderr = reference.communicate(timeout=600)
    assert reference.returncode == 0, stderr[-2000:]
    total = len((whole / "metrics.csv").read_text().splitlines()) - 1
    assert 1 <= done < total, (done, total)  # stopped mid-run, checkpointed where it stopped

    r = subprocess.run(cli + ["--resume", str(out), "--no-progress"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"resumed {out} at chunk {done}" in r.stdout
    for name in ("metrics.csv", "episodes.csv", "eval.json"):
        assert (out / name).read_text() == (whole / name).read_text(), name
    (step, resumed), (step_whole, uninterrupted) = _final_state(out), _final_state(whole)
    assert step == step_whole == total
    assert [p for p, _ in resumed] == [p for p, _ in uninterrupted]
    for (path, a), (_, b) in zip(resumed, uninterrupted):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=jax.tree_util.keystr(path))


def test_checkpoint_on_every_chunk_and_rerun_of_a_finished_run(tmp_path):
    """A timed checkpoint on the last chunk, then the final save of the same step; and a resume of
    a run whose budget is spent: neither may save a step twice."""
    out = str(tmp_path / "run")
    cfg = C.preset("tiny", episodes=4, num_seeds=1)
    first = runner.train(cfg, C.hypers(), out, progress=False, checkpoint_every_s=0.0)
    again = runner.train(None, None, out, resume=True, progress=False, checkpoint_every_s=0.0)
    assert first["episodes"] == again["episodes"] == [4]


def test_a_timed_checkpoint_is_not_taken_on_the_last_chunk(tmp_path):
    """A timed save due after the chunk that spends the budget is left to the final save, so a finished run's last
    checkpoint leaves the replay out however often timed saves come; the chunks before it keep their replay."""
    import orbax.checkpoint as ocp

    from rsprior_jax import rundir

    out = str(tmp_path / "run")
    runner.train(C.preset("tiny", episodes=4, num_seeds=1), C.hypers(), out, progress=False, checkpoint_every_s=0.0,
                 log=lambda *_: None)
    manager = ocp.CheckpointManager(os.path.join(out, "checkpoints"),
                                    options=ocp.CheckpointManagerOptions(create=False))
    steps = manager.all_steps()
    assert len(steps) >= 2  # timed saves came after the chunks before the last
    assert rundir._without_replay(manager, steps[-1])
    assert not any(rundir._without_replay(manager, step) for step in steps[:-1])


def test_a_stop_after_the_chunk_that_spends_the_budget_saves_no_replay_and_the_resume_finishes_alike(tmp_path):
    """A stop that comes after the chunk that spent the budget (here `max_chunks`, as a signal there would) saves
    that chunk without the replay, as the finished run's last checkpoint; the resume trains nothing and ends as the
    run never stopped did."""
    import orbax.checkpoint as ocp

    from rsprior_jax import rundir

    cfg = C.preset("tiny", episodes=4, num_seeds=1)
    whole, part = str(tmp_path / "whole"), str(tmp_path / "part")
    done = runner.train(cfg, C.hypers(), whole, progress=False, log=lambda *_: None)
    options = ocp.CheckpointManagerOptions(create=False)
    last = ocp.CheckpointManager(os.path.join(whole, "checkpoints"), options=options).latest_step()
    stopped = runner.train(cfg, C.hypers(), part, progress=False, max_chunks=last, log=lambda *_: None)
    assert stopped == {"stopped": True, "chunk": last}
    manager = ocp.CheckpointManager(os.path.join(part, "checkpoints"), options=options)
    assert manager.all_steps() == [last] and rundir._without_replay(manager, last)
    again = runner.train(None, None, part, resume=True, progress=False, log=lambda *_: None)
    for key in ("episodes", "eval_success", "eval_crash", "eval_return"):
        assert again[key] == done[key], key
    for name in ("metrics.csv", "episodes.csv"):
        with open(os.path.join(part, name)) as a, open(os.path.join(whole, name)) as b:
            assert a.read() == b.read(), name


def test_a_callers_stop_request_stops_after_a_chunk_with_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    lines = []
    summary = runner.train(C.preset("tiny", episodes=400, num_seeds=1), C.hypers(), str(out), progress=False,
                           log=lines.append, should_stop=lambda: True)
    assert summary == {"stopped": True, "chunk": 1}
    assert any("stopped at chunk 1 (stop request)" in line for line in lines)
    assert [d for d in os.listdir(out / "checkpoints") if d.isdigit()] == ["1"]


def test_timed_checkpoints_written_while_training_hold_their_own_chunk(tmp_path):
    """Timed checkpoints are written in orbax's thread while the next chunk trains on the donated buffers: the
    checkpoint of chunk 2, stepped by one chunk, is the checkpoint of chunk 3 bit for bit."""
    from rsprior_jax import rundir

    out = str(tmp_path / "run")
    summary = runner.train(C.preset("tiny", episodes=400, num_seeds=2), C.hypers(), out, progress=False,
                           checkpoint_every_s=0.0, max_chunks=3, log=lambda *_: None)
    assert summary == {"stopped": True, "chunk": 3}
    trainer, second, *_ = rundir.load_run(out, step=2)
    _, third, *_ = rundir.load_run(out, step=3)
    stepped, _ = trainer.chunk(second)
    assert int(np.asarray(third.env_steps).min()) > 0
    pairs = zip(jax.tree_util.tree_leaves_with_path(stepped), jax.tree_util.tree_leaves(third))
    for (path, a), b in pairs:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=jax.tree_util.keystr(path))
