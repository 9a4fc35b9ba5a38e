"""experiments/compile_phases.py: XLA's compile timers summed by phase and by pass, per module, threads apart."""

import importlib.util
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("compile_phases", os.path.join(ROOT, "experiments", "compile_phases.py"))
C = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(C)

LOG = """\
I1222 14:33:12.500000   11 hlo_pass_pipeline.cc:303] Running HLO pass pipeline on module jit_chunk: optimization
I1222 14:33:12.500001   22 hlo_pass_pipeline.cc:303] Running HLO pass pipeline on module jit_evaluate: optimization
I1222 14:33:12.500002   11 hlo_pass_pipeline.cc:176] HLO pass: algsimp time: 2.0 ms (2000 us) (cumulative: 2 ms)
I1222 14:33:12.500003   22 hlo_pass_pipeline.cc:176] HLO pass: algsimp time: 5.0 ms (5000 us) (cumulative: 7 ms)
I1222 14:33:12.500004   11 hlo_pass_pipeline.cc:176] HLO pass: fusion time: 3.0 ms (3000 us) (cumulative: 3 ms)
I1222 14:33:12.500005   11 gpu_compiler.cc:1500] GpuCompiler::RunHloPasses for jit_chunk time: 1.2 s (1200000 us) (x)
I1222 14:33:12.500006   22 gpu_compiler.cc:1500] GpuCompiler::RunHloPasses for jit_evaluate time: 0.4 s (400000 us) (x)
I1222 14:33:12.500007   11 nvptx_compiler.cc:700] Compile [jit_chunk] to PTX time: 2.5 s (2500000 us) (x)
I1222 14:33:12.500008   11 some_other.cc:1] a line without a timer
"""


def test_phases_by_label_module_and_pass():
    res = C.phases(LOG.splitlines(), module="chunk")
    assert res["timer_lines"] == 6
    labels = {r["what"]: r["s"] for r in res["labels"]}
    assert labels["gpu_compiler.cc: GpuCompiler::RunHloPasses for <module>"] == pytest.approx(1.6)  # both modules
    assert labels["nvptx_compiler.cc: Compile <module> to PTX"] == pytest.approx(2.5)
    assert {r["what"]: r["s"] for r in res["passes"]} == pytest.approx({"algsimp": 0.007, "fusion": 0.003})
    assert res["passes_total_s"] == pytest.approx(0.010)
    # the chunk's own: its thread's passes only, not the evaluation's compiled beside it
    assert {r["what"]: r["s"] for r in res["module_passes"]} == pytest.approx({"algsimp": 0.002, "fusion": 0.003})
    assert {r["what"]: r["s"] for r in res["module_labels"]} == pytest.approx(
        {"gpu_compiler.cc: GpuCompiler::RunHloPasses for <module>": 1.2,
         "nvptx_compiler.cc: Compile <module> to PTX": 2.5})
    longest = {r["what"]: r["s"] for r in res["modules_longest_timer"]}
    assert longest == pytest.approx({"jit_chunk": 2.5, "jit_evaluate": 0.4})


def test_a_log_without_timers_is_refused(tmp_path):
    path = tmp_path / "plain.log"
    path.write_text("nothing timed here\n")
    out = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "compile_phases.py"), str(path)],
                         capture_output=True, text=True)
    assert out.returncode != 0 and "no timer lines" in out.stderr


def test_a_real_cpu_log(tmp_path):
    """The CPU compiler's own timers, read from a real log (one small jitted loop)."""
    env = {**os.environ, "TF_CPP_MIN_LOG_LEVEL": "0", "TF_CPP_VMODULE": "cpu_compiler=1,hlo_pass_pipeline=1",
           "JAX_PLATFORMS": "cpu"}
    code = ("import jax, jax.numpy as jnp\n"
            "def chunk(x):\n    return jax.lax.fori_loop(0, 3, lambda i, x: jnp.sin(x) @ x.T, x)\n"
            "jax.jit(chunk)(jnp.ones((8, 8))).block_until_ready()\n")
    log = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stderr
    res = C.phases(log.splitlines(), module="chunk")
    assert any("jit_chunk" == r["what"] for r in res["modules_longest_timer"])
    assert res["module_passes"] and res["module_passes_total_s"] > 0
