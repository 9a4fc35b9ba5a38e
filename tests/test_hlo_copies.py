"""experiments/hlo_copies.py: an optimised module's copies by computation, with their loop and branch chain."""

import gzip
import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("hlo_copies", os.path.join(ROOT, "experiments", "hlo_copies.py"))
H = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(H)

MODULE = """\
HloModule jit_chunk

%skip (arg_tuple.1: (f32[10,64], s32[10])) -> (f32[10,64], s32[10]) {
  %arg_tuple.1 = (f32[10,64]{1,0}, s32[10]{0}) parameter(0)
  %gte.1 = f32[10,64]{1,0} get-tuple-element(%arg_tuple.1), index=0
  %copy.1 = f32[10,64]{1,0} copy(%arg_tuple.1#0)
  %copy.2 = s32[10]{0} copy(%arg_tuple.1#1)
  ROOT %tuple.1 = (f32[10,64]{1,0}, s32[10]{0}) tuple(%copy.1, %copy.2)
}

%update (arg_tuple.2: (f32[10,64], s32[10])) -> (f32[10,64], s32[10]) {
  %arg_tuple.2 = (f32[10,64]{1,0}, s32[10]{0}) parameter(0)
  %fusion.1 = f32[10,64]{1,0} fusion(%arg_tuple.2), kind=kLoop, calls=%fused
  %copy.3 = f32[10,64]{1,0} copy(%fusion.1)
  ROOT %tuple.2 = (f32[10,64]{1,0}, s32[10]{0}) tuple(%copy.3, %arg_tuple.2)
}

%body (p: (s32[], f32[10,64], s32[10])) -> (s32[], f32[10,64], s32[10]) {
  %p = (s32[], f32[10,64]{1,0}, s32[10]{0}) parameter(0)
  %cond.1 = (f32[10,64]{1,0}, s32[10]{0}) conditional(%pred, %p, %p), true_computation=%update, \
false_computation=%skip, metadata={op_name="jit(chunk)/while/body/cond"}
  %copy.4 = f32[10,64]{1,0} copy(%cond.1#0)
  ROOT %t = (s32[], f32[10,64]{1,0}, s32[10]{0}) tuple(%i, %copy.4, %cond.1)
}

ENTRY %main.1 (a: f32[10,64]) -> f32[10,64] {
  %a = f32[10,64]{1,0} parameter(0)
  %while.1 = (s32[], f32[10,64]{1,0}, s32[10]{0}) while(%init), condition=%c, body=%body, \
backend_config={"known_trip_count":{"n":"100"}}
  ROOT %r = f32[10,64]{1,0} get-tuple-element(%while.1), index=1
}
"""


def test_copies_by_computation_with_their_chain(tmp_path):
    res = H.copies(MODULE)
    assert res["entry"] == "main.1" and res["copies"] == 4
    by = {c["computation"]: c for c in res["computations"]}
    skip = by["skip"]
    assert skip["copies"] == 2 and skip["bytes"] == 10 * 64 * 4 + 10 * 4
    assert skip["sources"] == {"parameter element": 2}
    assert [(s["opcode"], s.get("trip_count"), s.get("branch")) for s in skip["chain"]] == [
        ("while", 100, None), ("conditional", None, "false")]
    assert by["update"]["sources"] == {"fusion": 1}
    assert by["update"]["chain"][-1]["branch"] == "true"
    assert by["body"]["sources"] == {"conditional element": 1}
    path = tmp_path / "m.txt.gz"
    with gzip.open(path, "wt") as f:
        f.write(MODULE)
    H.main([str(path), "--out", str(tmp_path / "c.json")])
    assert (tmp_path / "c.json").exists()
