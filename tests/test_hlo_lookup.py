# ruff: noqa: E501  (the HLO text below keeps its long lines, as XLA writes them)
"""experiments/hlo_lookup.py: a profile's instruction names found in an optimised HLO module's text, with the
loops and branches that lead to them."""

import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("hlo_lookup", os.path.join(ROOT, "experiments", "hlo_lookup.py"))
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)

MODULE = """HloModule jit_chunk

%fused_dus.1 (param_0: f32[100,2], param_1: f32[1,2], param_2: s32[]) -> f32[100,2] {
  %param_0 = f32[100,2]{1,0} parameter(0)
  ROOT %dynamic-update-slice.1 = f32[100,2]{1,0} dynamic-update-slice(%param_0, %param_1, %param_2), metadata={op_name="jit(chunk)/while/body/dynamic_update_slice"}
}

%branch_update (arg: f32[100,2]) -> f32[100,2] {
  %arg = f32[100,2]{1,0} parameter(0)
  ROOT %loop_dynamic_update_slice_fusion.81 = f32[100,2]{1,0} fusion(%arg, %c, %i), kind=kLoop, calls=%fused_dus.1, metadata={op_name="jit(chunk)/while/body/cond/dynamic_update_slice"}
}

%branch_keep (arg.1: f32[100,2]) -> f32[100,2] {
  ROOT %arg.1 = f32[100,2]{1,0} parameter(0)
}

%body (p: (s32[], f32[100,2])) -> (s32[], f32[100,2]) {
  %p = (s32[], f32[100,2]) parameter(0)
  %cond.7 = f32[100,2]{1,0} conditional(%pred, %x, %x), branch_computations={%branch_keep, %branch_update}, metadata={op_name="jit(chunk)/while/body/cond"}
  ROOT %t = (s32[], f32[100,2]) tuple(%i, %cond.7)
}

%condition (p.1: (s32[], f32[100,2])) -> pred[] {
  ROOT %lt = pred[] compare(%a, %b), direction=LT
}

ENTRY %main.9 (x: f32[100,2]) -> (s32[], f32[100,2]) {
  %x = f32[100,2]{1,0} parameter(0)
  ROOT %while.3 = (s32[], f32[100,2]) while(%init), condition=%condition, body=%body, backend_config={"known_trip_count":{"n":"100"}}, metadata={op_name="jit(chunk)/while"}
}
"""


def test_lookup_finds_a_traces_name_with_its_op_fused_ops_and_the_loops_around_it():
    res = H.lookup(MODULE, ["loop_dynamic_update_slice_fusion_81", "nowhere.1"])
    hit = res["loop_dynamic_update_slice_fusion_81"]  # a trace writes '.' as '_'
    assert hit["found"] and hit["name"] == "loop_dynamic_update_slice_fusion.81"
    assert hit["definition"].startswith("ROOT %loop_dynamic_update_slice_fusion.81 = f32[100,2]{1,0} fusion(")
    assert hit["op"] == "jit(chunk)/while/body/cond/dynamic_update_slice"
    assert hit["fused_ops"] == ["jit(chunk)/while/body/dynamic_update_slice"]
    assert hit["computation"] == "branch_update"
    assert [(c["instruction"], c["opcode"], c["trip_count"]) for c in hit["chain"]] == [
        ("while.3", "while", 100), ("cond.7", "conditional", None)]
    assert res["nowhere.1"] == {"found": False}
