"""`python -m rsprior_jax.bench` runs end to end and writes a complete JSON report."""

import json
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_bench_quick_json(tmp_path):
    path = tmp_path / "bench.json"
    cmd = [sys.executable, "-m", "rsprior_jax.bench", "--quick", "--env", "env1", "--physics", "kinematic",
           "--batch-sizes", "4", "--scan-length", "2", "--repeats", "1", "--seq-steps", "3",
           "--n-beams", "16", "--camera-width", "8", "--camera-height", "6", "--json", str(path),
           "--sections", "env,train,runs,seq_train,state_update,profile", "--episodes", "4", "--runs", "2",
           "--seq-train-steps", "5", "--profile-dir", str(tmp_path / "prof"), "--profile-top", "5",
           "--modes", "coalesce,map"]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}  # the suite's compile cache: tests/conftest.py
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sequential" in proc.stdout and "kinematic" in proc.stdout

    report = json.loads(path.read_text())
    assert {"date", "device", "versions", "config", "sequential", "env"} <= set(report)
    assert "partial" not in report  # the finished bench's file
    assert report["device"]["platform"] and report["device"]["device_kind"]
    assert report["versions"]["jax"] and report["versions"]["mujoco"]
    cfg = report["config"]
    assert (cfg["env"], cfg["n_beams"], cfg["camera_width"], cfg["camera_height"]) == ("env1", 16, 8, 6)
    assert cfg["substeps"] >= 1 and cfg["scan_length"] == 2 and cfg["batch_sizes"] == [4]

    seq = report["sequential"]
    assert seq["steps_per_run"] == 3 and len(seq["times_s"]) == 1
    assert 0 < seq["steps_per_s"]["min"] <= seq["steps_per_s"]["median"] <= seq["steps_per_s"]["max"]

    (res,) = report["env"]
    assert res["physics"] == "kinematic" and res["batch_size"] == 4 and res["env_steps_per_run"] == 8
    assert res["compile_s"] > 0 and len(res["times_s"]) == 1 and all(t > 0 for t in res["times_s"])
    rates = res["steps_per_s"]
    assert 0 < rates["min"] <= rates["median"] <= rates["max"]
    assert res["speedup_vs_sequential"] > 0

    tr = report["train"]
    assert tr["preset_config"]["episodes"] == 4 and tr["chunks"] >= 1 and tr["compile_s"] > 0
    assert tr["wall_s"] > tr["chunk_s_total"] > 0 and tr["amortised_steps_per_s"] > 0
    assert tr["env_steps"] == tr["chunks"] * tr["preset_config"]["chunk_steps"] * tr["preset_config"]["num_envs"] * 2
    assert 0 < tr["budget_env_steps"] <= tr["env_steps"] and tr["budget_steps_per_s"] <= tr["amortised_steps_per_s"]
    assert tr["memory_analysis"] and tr["speedup_vs_sequential"] > 0 and tr["finished"]
    (runs,) = report["runs"]
    assert runs["num_runs"] == 2 and runs["runs_per_s"] > 0 and runs["speedup_vs_sequential_runs"] > 0
    sq = report["seq_train"]
    assert sq["steps"] == 5 and sq["step_s"] > 0 and sq["state_update_s"] > 0 and sq["estimated_run_wall_s"] > 0
    assert "training env1" in proc.stdout and "sequential training" in proc.stdout
    su = report["state_update"]
    assert su["num_runs"] == 2 and su["chunks_before"] >= 1
    for part in ("one_run", "in_turn", "at_once", "refresh"):
        assert su[part]["compile_s"] > 0 and 0 < su[part]["min_s"] <= su[part]["median_s"] <= su[part]["max_s"], part
    assert su["at_once_over_in_turn"] > 0 and "State-Net update" in proc.stdout
    assert list(su["modes"]) == ["coalesce", "map"]  # --modes: these, in this order
    assert su["modes"]["map"]["speedup_vs_map"] == 1.0 and su["modes"]["coalesce"]["speedup_vs_map"] > 0
    for m in su["modes"].values():
        assert all(0 < t["budget_env_steps"] <= t["env_steps"] for t in m["trainings"])
        assert 0 < m["budget_env_steps_per_s"]["median"] <= m["amortised_env_steps_per_s"]["median"]
    for phase in (r"state_update: at_once compiled in", r"state_update: coalesce training chunk compiled in",
                  r"state_update: map: training 1/", r"profile: training chunk compiled in",
                  r"profile: chunk \d+ \(with_update\) traced", r"profile: chunk \d+ \(\w+\) kernels ranked in"):
        # the progress notes on stderr, each stamped with the seconds since the start
        assert re.search(r"^\[\s*\d+\.\d s\] " + phase, proc.stderr, re.MULTILINE), phase
    pr = report["profile"]
    for kind in ("without_update", "with_update"):  # tiny: the first State-Net update comes within 4 episodes
        k = pr[kind]
        assert k["chunk"] > pr["warmup_chunks"] and k["chunk_s"] > 0 and k["source"] == "host threads"
        assert os.path.isdir(k["trace_dir"]) and 1 <= len(k["top"]) <= 5 and k["total_ms"] > 0
        assert all(r["total_ms"] > 0 and r["count"] >= 1 for r in k["top"])
        assert any(r["op"] and r["op"].startswith("jit(chunk)") for r in k["top"])  # named by its JAX op
    assert sorted(os.listdir(tmp_path / "prof")) == sorted(os.path.basename(pr[k]["trace_dir"]) for k in
                                                           ("without_update", "with_update"))
    assert "profile, chunk" in proc.stdout


def _trace(folder, events):
    import gzip

    where = folder / "plugins" / "profile" / "run"
    where.mkdir(parents=True)
    with gzip.open(where / "host.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)


def test_top_kernels_ranks_device_ops_or_else_the_host_threads_ops(tmp_path):
    from rsprior_jax.drivers import bench_profile

    meta = [{"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/host:CPU"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 10, "args": {"name": "python"}},
            {"ph": "M", "name": "thread_name", "pid": 1, "tid": 11, "args": {"name": "tf_XLAEigen/1"}}]
    host = [{"ph": "X", "pid": 1, "tid": 10, "name": "$api.py block_until_ready", "dur": 9000},
            {"ph": "X", "pid": 1, "tid": 11, "name": "ThunkExecutor::Execute", "dur": 5000},
            {"ph": "X", "pid": 1, "tid": 11, "name": "fusion.2", "dur": 1000},
            {"ph": "X", "pid": 1, "tid": 11, "name": "fusion.2", "dur": 2000},
            {"ph": "X", "pid": 1, "tid": 11, "name": "while.7", "dur": 1000}]
    _trace(tmp_path / "cpu", meta + host)
    k = bench_profile.top_kernels(str(tmp_path / "cpu"), 5, {"fusion.2": "jit(f)/dot_general"})
    assert k["source"] == "host threads" and k["total_ms"] == 4.0
    assert [(r["name"], r["total_ms"], r["count"], r["container"], r["op"]) for r in k["top"]] == [
        ("fusion.2", 3.0, 2, False, "jit(f)/dot_general"), ("while.7", 1.0, 1, True, None)]
    assert k["top"][0]["share"] == 0.75
    assert k["top"][0]["hlo_ops"] == []  # these events name no instruction
    device = [{"ph": "M", "name": "process_name", "pid": 2, "args": {"name": "/device:GPU:0"}},
              {"ph": "X", "pid": 2, "tid": 1, "name": "loop_fusion_3", "dur": 500},
              *[{"ph": "X", "pid": 2, "tid": 1, "name": "memcpy32_post", "dur": d, "args": {"hlo_op": h}}
                for d, h in ((100, "copy.4"), (500, "copy.9"), (250, "copy.4"), (50, "dynamic-update-slice.1"))]]
    _trace(tmp_path / "gpu", meta + host + device)
    k = bench_profile.top_kernels(str(tmp_path / "gpu"), 5, {"copy.9": "jit(f)/while/body/copy"},
                                  {"copy.9": "f32[24,16]{1,0} copy(f32[24,16]{0,1} %p)"}, per_kernel=2)
    assert k["source"] == "device" and [r["name"] for r in k["top"]] == ["memcpy32_post", "loop_fusion_3"]
    # an op-less kernel (a copy, a library kernel) named by the instructions that launched it, by time
    assert k["top"][0]["hlo_ops"] == [
        {"hlo_op": "copy.9", "op": "jit(f)/while/body/copy", "hlo": "f32[24,16]{1,0} copy(f32[24,16]{0,1} %p)",
         "total_ms": 0.5, "count": 1},
        {"hlo_op": "copy.4", "op": None, "hlo": None, "total_ms": 0.35, "count": 2}]


def test_hlo_ops_name_each_instruction_by_its_jax_op():
    import jax
    import jax.numpy as jnp

    from rsprior_jax.drivers import bench_profile

    text = jax.jit(lambda a, b: jnp.tanh(a @ b).sum()).lower(jnp.ones((8, 8)), jnp.ones((8, 8))).compile().as_text()
    ops = bench_profile.hlo_ops(text)
    assert ops and any(v.startswith("jit(") for v in ops.values())
    assert any("dot_general" in v for v in ops.values()) and any("tanh" in v for v in ops.values())
    defs = bench_profile.hlo_instructions(text)
    assert set(ops) <= set(defs) and all("metadata=" not in d and len(d) <= 200 for d in defs.values())
    assert any(" dot(" in d or "custom-call(" in d or "fusion(" in d for d in defs.values())


def test_a_stopped_bench_keeps_what_it_measured_in_its_json(tmp_path, monkeypatch):
    """The JSON is written after each measurement: a bench stopped at its time limit keeps the parts done."""
    import pytest

    from rsprior_jax.drivers import bench

    calls = []

    def fake_env(env, batch, *a, **k):
        calls.append(batch)
        if len(calls) == 2:
            raise KeyboardInterrupt  # stands in for the time limit's signal
        return {"batch_size": batch, "steps_per_s": {"median": 1.0}}

    monkeypatch.setattr(bench, "bench_env", fake_env)
    out = tmp_path / "b.json"
    with pytest.raises(KeyboardInterrupt):
        bench.main(["--sections", "env", "--no-sequential", "--physics", "kinematic", "--batch-sizes", "4,8",
                    "--json", str(out)])
    kept = json.loads(out.read_text())
    assert kept["partial"] is True and [r["batch_size"] for r in kept["env"]] == [4]

    # Stopped during the first batch size: the sequential baseline measured before it is kept.
    calls.clear()
    calls.append(None)  # the next fake_env call is the second: it stops
    monkeypatch.setattr(bench, "bench_sequential", lambda *a, **k: {"steps_per_s": {"median": 2.0}})
    with pytest.raises(KeyboardInterrupt):
        bench.main(["--sections", "env", "--physics", "kinematic", "--batch-sizes", "4", "--json", str(out)])
    kept = json.loads(out.read_text())
    assert kept["partial"] is True and kept["sequential"] == {"steps_per_s": {"median": 2.0}} and kept["env"] == []


def test_bad_size_lists_are_refused_with_one_sentence(capsys):
    import pytest

    from rsprior_jax.drivers import bench
    assert bench.parse_args(["--batch-sizes", "4,8", "--runs", "1,3"]).batch_sizes == (4, 8)
    for flag, text in (("--batch-sizes", "0"), ("--batch-sizes", "4,x"), ("--runs", "-1"), ("--runs", ",")):
        with pytest.raises(SystemExit) as e:
            bench.parse_args([flag, text])
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.endswith(f"{flag} {text!r}: give positive integers separated by commas, e.g. "
                            f"{'256,1024' if flag == '--batch-sizes' else '1,10'}."), err
    assert bench.parse_args(["--modes", "vmap,map"]).modes == ("vmap", "map")
    for text in ("bogus", "map,map", ","):
        with pytest.raises(SystemExit) as e:
            bench.parse_args(["--modes", text])
        assert e.value.code == 2 and "--modes takes distinct names of map, vmap, coalesce" in capsys.readouterr().err


def test_state_update_without_the_event_parts(monkeypatch):
    """--no-update-parts: no training to the first update and no parts, only the modes' trainings, and the table
    prints the modes alone."""
    import pytest

    from rsprior_jax import config as C
    from rsprior_jax.drivers import bench, bench_state_update as bsu, bench_table

    assert bench.parse_args([]).update_parts and not bench.parse_args(["--no-update-parts"]).update_parts
    monkeypatch.setattr(bsu, "make_train", lambda *a, **k: pytest.fail("the parts' trainer was built"))
    training = {"chunks": 3, "chunks_with_update": 1, "chunk_with_update_median_s": 0.5,
                "chunk_without_update_median_s": None}
    mode = {"num_runs": 2, "compile_s": 1.0, "amortised_env_steps_per_s": {"median": 5.0},
            "budget_env_steps_per_s": {"median": 4.0}, "trainings": [training]}
    monkeypatch.setattr(bsu, "bench_state_update_modes", lambda config, **kw: {m: dict(mode) for m in kw["modes"]})
    seen = []
    res = bsu.bench_state_update(C.preset("tiny"), parts=False, modes=("map", "coalesce"), on_part=seen.append)
    assert res["parts"] is False and not {"one_run", "in_turn", "at_once", "chunks_before"} & set(res)
    assert list(res["modes"]) == ["map", "coalesce"] and res["modes"]["coalesce"]["speedup_vs_map"] == 1.0
    assert seen and seen[0]["modes"] == {}  # reported before the trainings too
    device = {"device_kind": "cpu", "platform": "cpu", "device_count": 1, "host_processor": "x86_64", "host_cpus": 2}
    config = {"env": "env1", "n_beams": 40, "camera_width": 32, "camera_height": 24, "substeps": 4, "scan_length": 1,
              "repeats": 1}
    table = bench_table.table({"device": device, "config": config, "versions": {"jax": "-", "mujoco": "-"}, "env": [],
                          "state_update": res})
    row = r"^coalesce\s+2\s+1\.0\s+5\s+4\s+1\.00\s+3\s+1\s+0\.500\s+-\s+-$"  # one training: no repeats to compare
    assert "State-Net update (" not in table and re.search(row, table, re.MULTILINE), table
    twice = {"trainings": [training, training], "repeats_bit_identical": False}  # two repeats that differ
    res["modes"]["coalesce"] = {**res["modes"]["coalesce"], **twice}
    table = bench_table.table({"device": device, "config": config, "versions": {"jax": "-", "mujoco": "-"}, "env": [],
                          "state_update": res})
    assert re.search(row.replace(r"-\s+-$", r"-\s+no$"), table, re.MULTILINE), table


def test_tree_digest_tells_bit_identical_parameters_apart():
    """The trainings' parameter digests (``repeats_bit_identical``): equal only for the same values bit for bit."""
    import numpy as np

    from rsprior_jax.drivers.bench_state_update import tree_digest

    tree = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": (np.ones(2, np.int32),)}
    same = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": (np.ones(2, np.int32),)}
    assert tree_digest(tree) == tree_digest(same) and len(tree_digest(tree)) == 64
    ulp = {**tree, "a": tree["a"].copy()}
    ulp["a"][1, 2] = np.nextafter(ulp["a"][1, 2], np.float32(np.inf))  # one float one ulp apart
    assert tree_digest(ulp) != tree_digest(tree)
    assert tree_digest({**tree, "a": tree["a"].reshape(3, 2)}) != tree_digest(tree)  # same bytes, another shape
    assert tree_digest({**tree, "a": tree["a"].view(np.int32)}) != tree_digest(tree)  # same bytes, another dtype


def test_one_training_has_no_repeats_to_compare():
    from rsprior_jax.drivers.bench_state_update import repeats_bit_identical

    assert repeats_bit_identical([{"params_sha256": "a"}]) is None
    assert repeats_bit_identical([{"params_sha256": "a"}, {"params_sha256": "a"}]) is True
    assert repeats_bit_identical([{"params_sha256": "a"}, {"params_sha256": "b"}]) is False


def test_budget_env_steps_stop_at_each_runs_last_budget_episode():
    """A finished run's steps count up to the step its last budget episode ended (its log's ``env_step``), not the
    steps its envs take while the other runs finish; a run short of its budget counts all its steps."""
    from types import SimpleNamespace

    import numpy as np

    from rsprior_jax.drivers.measure import budget_env_steps

    log = np.array([[3, 5, 9], [4, 7, 0]], np.int32)  # run 1 has done 2 of its 3 episodes
    runs = SimpleNamespace(episode_log={"env_step": log}, episodes=np.array([3, 2]), env_steps=np.array([12, 11]))
    assert budget_env_steps(runs, episodes=3, num_envs=4) == (9 + 11) * 4
    runs.episodes = np.array([3, 3])
    runs.episode_log = {"env_step": np.array([[3, 5, 9], [4, 7, 10]], np.int32)}
    assert budget_env_steps(runs, episodes=3, num_envs=4) == (9 + 10) * 4
