"""`python -m rsprior_jax.bench` runs end to end and writes a complete JSON report."""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_bench_quick_json(tmp_path):
    path = tmp_path / "bench.json"
    cmd = [sys.executable, "-m", "rsprior_jax.bench", "--quick", "--env", "env1", "--physics", "kinematic",
           "--batch-sizes", "4", "--scan-length", "2", "--repeats", "1", "--seq-steps", "3",
           "--n-beams", "16", "--camera-width", "8", "--camera-height", "6", "--json", str(path),
           "--sections", "env,train,runs,seq_train,state_update", "--episodes", "4", "--runs", "2",
           "--seq-train-steps", "5"]
    env = {**os.environ, "JAX_PLATFORMS": "cpu",
           "RSPRIOR_JAX_CACHE": os.path.join(os.environ.get("TMPDIR", "/tmp"), "rsprior_jax_test_xla")}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sequential" in proc.stdout and "kinematic" in proc.stdout

    report = json.loads(path.read_text())
    assert {"date", "device", "versions", "config", "sequential", "env"} <= set(report)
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
