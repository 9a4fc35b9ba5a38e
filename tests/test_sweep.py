"""The sweep: grid parsing, a 2x2 grid x 2 seeds sharded over 4 forced host devices (with the GPU default's
coalesced, grouped State-Net updates), and an
interrupted (SIGINT mid-chunk, then a chunk limit) 2x2 grid x 1 seed sweep on one device that
resumes to the same results per grid point as the uninterrupted one.

On the CPU backend the results are not bit-identical across forced host device counts
(XLA's threaded CPU convolutions of the batched State-Net update sum in another order), so
the resume is compared on one device."""

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.drivers import memory, sweep, sweep_report
from rsprior_jax.train import DIAGNOSTICS, make_train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRID = "w_causality=5,15 w_repeatability=1,15"
OUTCOME = ("success_rate", "crash_ratio", "mean_return", "return_auc", "episodes", "diverged")


# The GPU default's State-Net updates (the tiny preset's are "map" with "patches"), for the sharded sweep; its
# 16-wide groups need 16 runs on a device, more than this has.
DEFAULT_UPDATES = ("state_update_mode=coalesce", "coalesce_group=2", "conv_impl=slices", "refresh_successors=true")


def _args(seeds, sets=()):
    # 16 episodes, the first State-Net update after 4: the grid points' runs part after it.
    return ["--env", "env1", "--preset", "tiny", "--grid", GRID, "--seeds", str(seeds), "--episodes", "16",
            "--no-progress", "--set", "random_episodes=4", "state_update_every=4", *sets]


def _env(devices):
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return env


def _cmd(out, *extra, seeds=2, sets=()):
    return [sys.executable, "-m", "rsprior_jax.sweep", *_args(seeds, sets), "--out", str(out), *extra]


def _sweep(out, *extra, devices=1, seeds=2, sets=(), **kw):
    return subprocess.run(_cmd(out, *extra, seeds=seeds, sets=sets), cwd=ROOT, env=_env(devices), capture_output=True,
                          text=True, timeout=900, **kw)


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
    per_run = memory.bytes_per_run(cfg)
    assert per_run > cfg.num_envs * cfg.buffer_capacity * 32 * 24 * 3  # the camera replay alone
    assert memory.auto_chunk_size(cfg, 100, 4, budget=per_run * memory.MEMORY_FACTOR * 5) == 20
    assert memory.auto_chunk_size(cfg, 100, 4, budget=per_run * memory.MEMORY_FACTOR * 5, per_run_bytes=1) == 100
    assert memory.auto_chunk_size(cfg, 6, 4, budget=1e15) == 8  # all runs, padded to the devices
    assert memory.auto_chunk_size(cfg, 6, 4, budget=1) == 4  # at least one run per device


def test_the_chunks_runs_are_one_runs_state_with_the_chunks_run_axis():
    """The sweep takes the chunk's argument shapes from one run's state (``memory.one_run``, the memory estimate's
    trace) instead of tracing the sharded ``init`` again: they must be what that ``init`` makes."""
    import jax

    cfg = C.preset("tiny")
    one = memory.one_run(cfg)
    plan = sweep.Sweep(cfg, {k: float(v) for k, v in O.build("tiny")[1].items()}, {"w_reg": [1.0, 3.0]}, 2)
    mesh = sweep._mesh()
    n = 4 * mesh.size
    init, _ = sweep._compiled(make_train(cfg.replace(num_seeds=n // mesh.size)), mesh)
    keys, hyp = plan.init_args([0, 1, 2, 3] * mesh.size)
    want = jax.eval_shape(init, keys, hyp)
    got = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct((n, *x.shape[1:]), x.dtype), one)
    assert jax.tree_util.tree_structure(got) == jax.tree_util.tree_structure(want)
    for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert (g.shape, g.dtype) == (w.shape, w.dtype)


def test_sharded_sweep_and_interrupted_resume_agree(tmp_path):
    # 4 forced host devices, all 8 runs in one chunk (2 per device), with the GPU default's grouped, coalesced
    # State-Net updates (each device's runs wait for each other).
    ref = tmp_path / "sharded"
    r = _sweep(ref, "--chunk-size", "8", devices=4, sets=DEFAULT_UPDATES)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((ref / "sweep.json").read_text())["config"]["state_update_mode"] == "coalesce"
    rows = _results(ref)
    assert len(rows) == 8 and all(all(v != "" for v in row.values()) for row in rows.values())
    assert all(int(row["state_updates"]) == 3 for row in rows.values())  # at episodes 4, 8 and 12
    for name in ("summary.md", "heatmap.png", "sweep.json"):
        assert (ref / name).is_file()
    assert "Best weights" in (ref / "summary.md").read_text()
    assert all(int(row["episodes"]) == 16 for row in rows.values())
    for point in "0123":  # distinct seeds differ
        assert rows[(point, "0")]["return_auc"] != rows[(point, "1")]["return_auc"]
    assert len({rows[(p, "0")]["mean_return"] for p in "0123"}) > 1  # the weights matter

    # One device, one seed (4 runs), 2 runs per chunk: uninterrupted; then SIGINT in the first chunk,
    # a chunk limit, the rest.
    plain = tmp_path / "plain"
    r = _sweep(plain, "--chunk-size", "2", seeds=1)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = _results(plain)
    out = tmp_path / "resumed"
    proc = subprocess.Popen(_cmd(out, "--chunk-size", "2", seeds=1), cwd=ROOT, env=_env(1), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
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

    # A copy with a damaged in-flight checkpoint: one sentence, and runs 0..1 train from their start, as uninterrupted.
    damaged = tmp_path / "damaged"
    shutil.copytree(out, damaged)
    files = [os.path.join(d, f) for d, _, fs in os.walk(damaged / "inflight") for f in fs if "ocdbt" in d]
    big = max(files, key=os.path.getsize)
    with open(big, "r+b") as f:
        f.truncate(os.path.getsize(big) // 2)
    r = _sweep(damaged, "--chunk-size", "2", "--max-chunks", "1", seeds=1)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert "cannot be restored" in r.stdout and "Training runs 0..1 from their start." in r.stdout, r.stdout
    for i in range(2):
        got = json.loads((damaged / "runs" / f"run_{i:05d}.json").read_text())
        want = json.loads((plain / "runs" / f"run_{i:05d}.json").read_text())
        assert {c: got[c] for c in OUTCOME} == {c: want[c] for c in OUTCOME}, i

    r = _sweep(out, "--chunk-size", "2", "--max-chunks", "1", seeds=1)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "continuing the interrupted chunk of runs 0..1" in r.stdout
    assert sorted(os.listdir(out / "runs")) == [f"run_{i:05d}.json" for i in range(2)]
    assert not (out / "results.csv").exists()

    r = _sweep(out, seeds=1)  # the chunk size is taken from sweep.json
    assert r.returncode == 0, r.stderr[-3000:]
    assert "2 of 4 runs done" in r.stdout
    again = _results(out)
    assert not [d for d in os.listdir(out / "inflight") if d.isdigit()]  # the finished chunk's state is gone
    for key, row in rows.items():
        assert {c: again[key][c] for c in OUTCOME} == {c: row[c] for c in OUTCOME}, key

    r = _sweep(out, "--hyper", "lr_q=0.01", seeds=1)  # other arguments: refused, nothing touched
    assert r.returncode == 1 and "holds a different sweep" in r.stderr


def test_parse_points():
    points = sweep.parse_points([["base"], ["low_tol", "reward_change_tol=0.002"],
                                 ["quantile", "dynamics_pair_frac=0.1", "causality_pair_frac=0.3"]])
    assert points == [("base", {}), ("low_tol", {"reward_change_tol": 0.002}),
                      ("quantile", {"dynamics_pair_frac": 0.1, "causality_pair_frac": 0.3})]
    s = sweep.Sweep(C.preset("tiny"), {k: float(v) for k, v in C.hypers().items()}, {}, 3, named=points)
    assert s.point_names == ["base", "low_tol", "quantile"] and s.num_runs == 9
    assert s.axes == ["reward_change_tol", "dynamics_pair_frac", "causality_pair_frac"]
    assert s.run_hypers(4)["reward_change_tol"] == 0.002 and s.run_hypers(0)["reward_change_tol"] == pytest.approx(0.05)
    # the key of run r depends on its seed index only: every point sees the same seeds
    keys, hyp = s.init_args(list(range(9)))
    assert (keys[0] == keys[3]).all() and (keys[1] == keys[7]).all() and not (keys[0] == keys[1]).all()
    assert hyp["dynamics_pair_frac"].tolist() == [0, 0, 0, 0, 0, 0, *[pytest.approx(0.1)] * 3]
    assert "points" in s.manifest(3) and "points" not in sweep.Sweep(s.config, s.base_hypers, {"eps": [0.1]},
                                                                      3).manifest(3)


def test_results_columns_keep_a_hyperparameter_apart_from_the_diagnostic_of_its_name():
    """dynamics_pair_frac is a hyperparameter (the fraction asked for) and a diagnostic (the fraction measured):
    results.csv has one column for each, the diagnostic's named *_measured."""

    columns = ["dynamics_pair_frac", *sweep_report.RESULT_COLUMNS]
    assert len(columns) == len(set(columns)) and "dynamics_pair_frac_measured" in columns
    res = {"hypers": {"dynamics_pair_frac": 0.1}, "point": 1, "seed": 0, "episodes": 12, "chunk": 0,
           "chunk_runs": 2, "diverged": False, "diagnostics": {"dynamics_pair_frac": 0.97, "state_norm_mean": 2.5}}
    row = sweep_report.run_row(res, ["dynamics_pair_frac"])
    assert row["dynamics_pair_frac"] == 0.1 and row["dynamics_pair_frac_measured"] == 0.97
    assert row["state_norm_mean"] == 2.5 and math.isnan(row["causality_pair_frac_measured"])


BASE = {k: float(v) for k, v in C.hypers().items()}


@pytest.mark.parametrize("items, message", [
    ([["a"], ["a", "eps=0.2"]], "point name 'a' is given twice"),
    ([["a", "w_bogus=1"]], "unknown hyperparameter 'w_bogus' in point 'a'"),
    ([["a", "eps=nan"]], "must be finite numbers >= 0"),
    ([["a", "w_reg=-1"]], "must be finite numbers >= 0"),
    ([["a", "eps=x"]], "must be a number"),
    ([["a", "eps=2"]], "point 'a': hyperparameter eps=2.0 is invalid"),
    ([["eps=0.2"]], "has no name"),
    ([["a", "eps=0.2", "eps=0.3"]], "'eps' is given twice in point 'a'"),
    ([["a", "eps"]], "must look like name=value"),
    ([["a/b"]], "point name 'a/b' is invalid"),
    ([["a"], ["b", "eps=0.1"]], "points 'a' and 'b' give the same hyperparameters"),  # eps=0.1 is the base
    ([["a", "w_reg=1"], ["b", "w_reg=1.0"]], "points 'a' and 'b' give the same hyperparameters"),
])
def test_bad_points_fail_with_one_sentence(items, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        sweep.parse_points(items, BASE)


@pytest.mark.parametrize("extra, message", [
    (["--point", "a", "--point", "a", "eps=0.2"], "point name 'a' is given twice"),
    (["--point", "a", "--point", "b", "eps=0.1"], "give the same hyperparameters"),
    (["--point", "a", "--grid", "eps=0.1,0.2"], "not allowed with argument"),
])
def test_bad_points_on_the_cli_touch_nothing(tmp_path, extra, message):
    out = tmp_path / "s"
    r = subprocess.run([sys.executable, "-m", "rsprior_jax.sweep", "--preset", "tiny", "--out", str(out), *extra],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not out.exists()


def test_point_sweep_names_points_and_keeps_diagnostics(tmp_path, monkeypatch, capsys):
    out = tmp_path / "points"
    args = [a for a in _args(2) if a not in ("--grid", GRID)]
    cmd = [sys.executable, "-m", "rsprior_jax.sweep", *args, "--out", str(out),
           "--point", "base", "--point", "weak_causality", "w_causality=5", "w_repeatability=1"]
    r = subprocess.run(cmd, cwd=ROOT, env=_env(1), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Best point:" in r.stdout
    rows = _results(out)
    assert {(k, row["point_name"]) for k, row in rows.items()} == {
        (("0", "0"), "base"), (("0", "1"), "base"), (("1", "0"), "weak_causality"), (("1", "1"), "weak_causality")}
    assert rows[("0", "0")]["w_causality"] == "15.0" and rows[("1", "0")]["w_causality"] == "5.0"
    for (p, s), row in rows.items():
        res = json.loads((out / "runs" / f"run_{int(p) * 2 + int(s):05d}.json").read_text())
        assert res["point_name"] == row["point_name"] and res["state_updates"] >= 1
        # the run's env steps up to its 16th episode (4 envs a lockstep step): in results.csv and the run's file
        assert int(row["budget_env_steps"]) == res["budget_env_steps"] > 0 and res["budget_env_steps"] % 4 == 0
        assert set(res["diagnostics"]) == set(DIAGNOSTICS)
        assert all(v is not None and np.isfinite(v) for v in res["diagnostics"].values()), res["diagnostics"]
        assert all(np.isfinite(float(row[k])) for k in sweep_report.DIAGNOSTIC_COLUMNS.values())
        assert len(res["success_curve"]) == len(res["crash_curve"]) == 1  # 16 episodes, windows of 50
        assert res["crash_curve"][0] == pytest.approx(res["crash_ratio"])
        assert "probe_scores" not in res  # the priors have State-Net updates: their probe R^2 is a diagnostic
    # the chunks' timeline: every State-Net update of the runs in one of its chunks, each chunk timed
    timeline = json.loads((out / "timeline" / "runs_00000.json").read_text())
    assert timeline["members"] == [0, 3] and timeline["start_chunk"] == 0 and not timeline["stopped"]
    assert sum(n for _, n in timeline["chunks"]) == sum(int(row["state_updates"]) for row in rows.values()) > 0
    assert all(t > 0 for t, _ in timeline["chunks"])
    assert sum(t for t, _ in timeline["chunks"]) <= float(rows[("0", "0")]["chunk_wall_s"])
    summary = (out / "summary.md").read_text()
    assert "| base |" in summary and "| weak_causality |" in summary and "heading probe R^2" in summary
    with open(out / "points.csv") as f:
        points = list(csv.DictReader(f))
    assert [p["point_name"] for p in points] == ["base", "weak_causality"]
    for p in points:
        seeds = [float(v) for v in p["success_per_seed"].split(";")]
        assert float(p["success_mean"]) == pytest.approx(np.mean(seeds))
        assert float(p["success_mean_lo"]) <= float(p["success_mean"]) <= float(p["success_mean_hi"])
    assert (out / "points.png").is_file()

    # The same command on the finished folder writes the report again and builds no trainer.
    table = (out / "results.csv").read_text()
    os.remove(out / "summary.md")
    monkeypatch.setattr(sweep, "make_train", lambda *a, **k: pytest.fail("a finished sweep built a trainer"))
    assert sweep.main(cmd[3:]) == 0
    assert "4 of 4 runs done, 0 chunk(s) to go" in capsys.readouterr().out
    assert (out / "results.csv").read_text() == table and "| weak_causality |" in (out / "summary.md").read_text()
    monkeypatch.undo()

    # A stop after the training chunk that spent the runs' budget (as a signal there would come): their results are
    # written, as the uninterrupted sweep's, and no in-flight checkpoint (no replay) is saved.
    last = len(timeline["chunks"])

    class StopAtTheLastChunk:  # the sweep's StopSignals, set from the stop check after the last training chunk on
        signal, calls = None, 0

        def __enter__(self):
            return self

        def __exit__(self, *_):
            pass

        def __call__(self):
            self.calls += 1
            if self.calls >= last:
                self.signal = signal.SIGINT
            return self.signal is not None

    monkeypatch.setattr(sweep, "StopSignals", StopAtTheLastChunk)
    stopped_out = tmp_path / "stopped_at_the_end"
    assert sweep.main([str(stopped_out) if a == str(out) else a for a in cmd[3:]]) == 0
    printed = capsys.readouterr().out
    assert "after a finished chunk" in printed and "the chunk in flight is saved" not in printed, printed
    assert not (stopped_out / "inflight.json").exists()
    assert not [d for d in os.listdir(stopped_out / "inflight") if d.isdigit()]  # no step saved
    for r in range(4):
        a, b = (json.loads((d / "runs" / f"run_{r:05d}.json").read_text()) for d in (out, stopped_out))
        assert {k: v for k, v in a.items() if "wall" not in k} == {k: v for k, v in b.items() if "wall" not in k}, r
    assert not json.loads((stopped_out / "timeline" / "runs_00000.json").read_text())["stopped"]
