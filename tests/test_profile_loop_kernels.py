"""experiments/profile_loop_kernels.py: a profile's gradient-step kernels counted per step, in bands of time."""

import importlib.util
import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("profile_loop_kernels",
                                               os.path.join(ROOT, "experiments", "profile_loop_kernels.py"))
P = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(P)

LOOP_OP = "jit(chunk)/while/body/cond/branch_1_fun/while/body/vmap()/while/body/eval_jaxpr/"


def _profile(extra_ms=0.0):
    top = [
        {"name": "gemm", "op": LOOP_OP + "jvp(StateNet)/camera/conv1/dot_general", "total_ms": 8.0, "count": 200},
        {"name": "tiny", "op": LOOP_OP + "add", "total_ms": 0.6, "count": 300},
        {"name": "acting", "op": "jit(chunk)/while/body/vmap(StateNet)/camera/conv1", "total_ms": 5.0, "count": 10},
    ]
    return {"profile": {"with_update": {"chunk_s": 0.1, "total_ms": 13.6 + extra_ms, "top": top}}}


def test_launches_and_time_per_step_by_band():
    res = P.loop_kernels(_profile(), steps=100)
    assert res["loop_kernels"] == 2
    assert res["loop_launches_per_step"] == pytest.approx(5.0)
    assert res["loop_ms_per_step"] == pytest.approx(0.086)
    assert res["bands"]["<5us"] == pytest.approx({"launches_per_step": 3.0, "ms_per_step": 0.006})  # 2 us each
    assert res["bands"]["<50us"] == pytest.approx({"launches_per_step": 2.0, "ms_per_step": 0.08})  # 40 us each
    assert res["largest"][0]["op"] == "eval_jaxpr/jvp(StateNet)/camera/conv1/dot_general"


def test_an_incomplete_kernel_list_is_refused(tmp_path):
    path = tmp_path / "profile.json"
    path.write_text(json.dumps(_profile(extra_ms=50.0)))
    with pytest.raises(SystemExit, match="profile-top"):
        P.main([str(path), "--steps", "100"])
