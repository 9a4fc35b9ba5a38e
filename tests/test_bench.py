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
           "--n-beams", "16", "--camera-width", "8", "--camera-height", "6", "--json", str(path)]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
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
