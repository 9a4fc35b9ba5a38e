"""Failure modes: non-finite losses, bad run folders, interruption by a signal."""

import os
import signal
import subprocess
import sys
import time

import pytest

from rsprior_jax import config as C
from rsprior_jax.drivers import runner

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_non_finite_loss_stops_with_a_clear_message(tmp_path):
    cfg = C.preset("tiny", episodes=6, random_episodes=2, state_update_every=2, chunk_steps=10)
    out = tmp_path / "nan"
    with pytest.raises(runner.TrainingError, match=r"non-finite in chunk \d+.*last good checkpoint"):
        runner.train(cfg, C.hypers(lr_q=1e38), str(out), progress=False)
    assert (out / "metrics.csv").exists()  # what was logged so far is kept


def test_unwritable_run_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(runner.TrainingError, match="not writable"):
        runner.train(C.preset("tiny"), C.hypers(), str(blocker / "run"), progress=False)


def test_resume_needs_a_run(tmp_path):
    with pytest.raises(runner.TrainingError, match="cannot resume"):
        runner.train(None, None, str(tmp_path), resume=True, progress=False)


def test_sigint_saves_a_checkpoint_and_resume_continues(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "rsprior_jax", "train", "--preset", "tiny", "--episodes", "400", "--seeds", "1",
           "--out", str(out), "--no-progress", "--set", "chunk_steps=10"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not (out / "metrics.csv").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.5)
    assert (out / "metrics.csv").exists(), proc.communicate()[1][-2000:]
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-2000:]
    assert "--resume" in stdout
    steps = [d for d in os.listdir(out / "checkpoints") if d.isdigit()]
    assert steps, "no checkpoint written on SIGINT"
    done = max(int(s) for s in steps)
    r = subprocess.run([sys.executable, "-m", "rsprior_jax", "train", "--resume", str(out), "--no-progress",
                        "--max-chunks", str(done + 1)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert f"resumed {out} at chunk {done}" in r.stdout
    rows = (out / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) - 1 == done + 1


def test_checkpoint_on_every_chunk_and_rerun_of_a_finished_run(tmp_path):
    """A timed checkpoint on the last chunk, then the final save of the same step; and a resume of
    a run whose budget is spent: neither may save a step twice."""
    out = str(tmp_path / "run")
    cfg = C.preset("tiny", episodes=4, num_seeds=1)
    first = runner.train(cfg, C.hypers(), out, progress=False, checkpoint_every_s=0.0)
    again = runner.train(None, None, out, resume=True, progress=False, checkpoint_every_s=0.0)
    assert first["episodes"] == again["episodes"] == [4]


def test_a_callers_stop_request_stops_after_a_chunk_with_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    lines = []
    summary = runner.train(C.preset("tiny", episodes=400, num_seeds=1), C.hypers(), str(out), progress=False,
                           log=lines.append, should_stop=lambda: True)
    assert summary == {"stopped": True, "chunk": 1}
    assert any("stopped at chunk 1 (stop request)" in line for line in lines)
    assert [d for d in os.listdir(out / "checkpoints") if d.isdigit()] == ["1"]
