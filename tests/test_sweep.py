"""The sweep: grid parsing, a 2x2 grid x 2 seeds sharded over 4 forced host devices, and an
interrupted (SIGINT mid-chunk, then a chunk limit) sweep on one device that resumes to the
same results per (grid point, seed) as the uninterrupted one.

On the CPU backend the results are not bit-identical across forced host device counts
(XLA's threaded CPU convolutions of the batched State-Net update sum in another order), so
the resume is compared on one device."""

import csv
import os
import signal
import subprocess
import sys
import time

import pytest

from rsprior_jax import config as C
from rsprior_jax.drivers import sweep

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID = "w_causality=5,15 w_repeatability=1,15"
# 16 episodes, the first State-Net update after 4: the grid points' runs part after it.
ARGS = ["--env", "env1", "--preset", "tiny", "--grid", GRID, "--seeds", "2", "--episodes", "16", "--no-progress",
        "--set", "random_episodes=4", "state_update_every=4"]
OUTCOME = ("success_rate", "crash_ratio", "mean_return", "return_auc", "episodes", "diverged")


def _env(devices):
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    env.setdefault("RSPRIOR_JAX_CACHE", os.path.join(os.environ.get("TMPDIR", "/tmp"), "rsprior_jax_test_xla"))
    return env


def _sweep(out, *extra, devices=1, **kw):
    cmd = [sys.executable, "-m", "rsprior_jax.sweep", *ARGS, "--out", str(out), *extra]
    return subprocess.run(cmd, cwd=ROOT, env=_env(devices), capture_output=True, text=True, timeout=900, **kw)


def _results(out):
    with open(os.path.join(out, "results.csv")) as f:
        return {(r["point"], r["seed"]): r for r in csv.DictReader(f)}


def test_parse_grid():
    grid = sweep.parse_grid("w_temporal=1,3 w_reg=3")
    assert grid == {"w_temporal": [1.0, 3.0], "w_reg": [3.0]}
    assert sweep.parse_grid(["w_temporal=1,3", "w_reg=3"]) == grid
    points = sweep.grid_points({"a": [1, 2], "b": [3, 4, 5]})
    assert len(points) == 6 and points[0] == {"a": 1, "b": 3} and points[1] == {"a": 1, "b": 4}


@pytest.mark.parametrize("text, message", [
    ("", "grid is empty"),
    ("w_nonsense=1,2", "unknown grid name 'w_nonsense'"),
    ("w_causality=-1,2", "must be finite numbers >= 0"),
    ("w_causality=a,2", "must be a number"),
    ("w_causality=", "has no values"),
    ("w_causality", "must look like name=v1,v2"),
    ("w_reg=1 w_reg=2", "given twice"),
    ("eps=0.1,2", "must lie in [0, 1]"),
])
def test_bad_grids_fail_with_one_sentence(text, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        sweep.parse_grid(text)


def test_bad_grid_on_the_cli(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rsprior_jax.sweep", "--grid", "w_bogus=1", "--out", str(tmp_path / "s")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    assert "unknown grid name 'w_bogus'" in r.stderr and "Traceback" not in r.stderr


def test_chunk_size_from_memory_estimate():
    cfg = C.preset("tiny")
    per_run = sweep.bytes_per_run(cfg)
    assert per_run > cfg.num_envs * cfg.buffer_capacity * 32 * 24 * 3  # the camera replay alone
    assert sweep.auto_chunk_size(cfg, 100, 4, budget=per_run * sweep.MEMORY_FACTOR * 5) == 20
    assert sweep.auto_chunk_size(cfg, 6, 4, budget=1e15) == 8  # all runs, padded to the devices
    assert sweep.auto_chunk_size(cfg, 6, 4, budget=1) == 4  # at least one run per device


def test_sharded_sweep_and_interrupted_resume_agree(tmp_path):
    # 4 forced host devices, all 8 runs in one chunk (2 per device).
    ref = tmp_path / "sharded"
    r = _sweep(ref, "--chunk-size", "8", devices=4)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _results(ref)
    assert len(rows) == 8 and all(all(v != "" for v in row.values()) for row in rows.values())
    for name in ("summary.md", "heatmap.png", "sweep.json"):
        assert (ref / name).is_file()
    assert "Best weights" in (ref / "summary.md").read_text()
    assert all(int(row["episodes"]) == 16 for row in rows.values())
    for point in "0123":  # distinct seeds differ
        assert rows[(point, "0")]["return_auc"] != rows[(point, "1")]["return_auc"]
    assert len({rows[(p, "0")]["mean_return"] for p in "0123"}) > 1  # the weights matter

    # One device, 2 runs per chunk: uninterrupted; then SIGINT in the first chunk, a chunk limit, the rest.
    plain = tmp_path / "plain"
    r = _sweep(plain, "--chunk-size", "2")
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _results(plain)
    out = tmp_path / "resumed"
    cmd = [sys.executable, "-m", "rsprior_jax.sweep", *ARGS, "--out", str(out), "--chunk-size", "2"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=_env(1), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    line = ""
    while "training runs" not in line and time.time() < deadline:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    assert "training runs 0..1" in line, proc.communicate()[1][-3000:]
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr[-3000:]
    assert "the chunk in flight is saved" in stdout
    assert (out / "inflight.json").is_file() and not os.listdir(out / "runs")

    r = _sweep(out, "--chunk-size", "2", "--max-chunks", "2")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "continuing the interrupted chunk of runs 0..1" in r.stdout
    assert sorted(os.listdir(out / "runs")) == [f"run_{i:05d}.json" for i in range(4)]
    assert not (out / "results.csv").exists()

    r = _sweep(out)  # the chunk size is taken from sweep.json
    assert r.returncode == 0, r.stderr[-3000:]
    assert "4 of 8 runs done" in r.stdout
    again = _results(out)
    assert not [d for d in os.listdir(out / "inflight") if d.isdigit()]  # the finished chunk's state is gone
    for key, row in rows.items():
        assert {c: again[key][c] for c in OUTCOME} == {c: row[c] for c in OUTCOME}, key

    r = _sweep(out, "--hyper", "lr_q=0.01")  # other arguments: refused, nothing touched
    assert r.returncode == 1 and "holds a different sweep" in r.stderr
