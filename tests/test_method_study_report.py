"""experiments/method_study_report.py: the plan's choice rule, and no choice while an arm lacks seeds."""

import importlib.util
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "experiments", "method_study_report.py")
_spec = importlib.util.spec_from_file_location("method_study_report", SCRIPT)
R = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(R)


def _sweep(root, name, points, seeds, success):
    """A sweep folder: sweep.json naming `points` and `seeds`; runs for the (point, seed) keys of `success`."""
    d = root / name
    (d / "runs").mkdir(parents=True)
    (d / "sweep.json").write_text(json.dumps({"seeds": seeds, "points": [[p, {}] for p in points]}))
    for i, ((point, seed), s) in enumerate(sorted(success.items())):
        run = {"point_name": point, "seed": seed, "success_rate": s, "crash_ratio": 1 - s}
        (d / "runs" / f"run_{i:05d}.json").write_text(json.dumps(run))


def _choose(*dirs, expect=""):
    return subprocess.run([sys.executable, SCRIPT, "choose", *map(str, dirs), "--choose", "--expect", expect],
                          capture_output=True, text=True, cwd=ROOT)


def test_choice_rule_and_no_choice_from_part_of_the_arms(tmp_path):
    # default: mean 0.8 (not >= 0.85); aligned: mean 0.9, worst 0.85; static arm: mean 0.95, worst 0.9;
    # camera only: best of all, excluded by the rule.
    dyn = {("default", 0): 0.7, ("default", 1): 0.9, ("aligned", 0): 0.85, ("aligned", 1): 0.95}
    _sweep(tmp_path, "select_dynamic", ["default", "aligned"], 2, dyn)
    _sweep(tmp_path, "select_paper", ["default"], 2, {("default", 0): 0.9, ("default", 1): 1.0})
    _sweep(tmp_path, "select_camera_only", ["default"], 2, {("default", 0): 1.0, ("default", 1): 1.0})
    r = _choose(*sorted(tmp_path.iterdir()))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "paper|default|"

    del dyn[("aligned", 1)]  # one arm lacks a seed: no choice, and the message names it
    _sweep(tmp_path / "part", "select_dynamic", ["default", "aligned"], 2, dyn)
    r = _choose(tmp_path / "part" / "select_dynamic", tmp_path / "select_paper")
    assert r.returncode == 1 and r.stdout == ""
    assert "select_dynamic/aligned (1/2)" in r.stderr and "Traceback" not in r.stderr
    arms = R.load_arms([str(tmp_path / "part" / "select_dynamic")])
    assert R.unfinished([str(tmp_path / "part" / "select_dynamic")], arms) == ["select_dynamic/aligned (1/2)"]

    r = _choose(tmp_path / "select_dynamic", tmp_path / "select_paper", expect="select_dynamic,select_beams40")
    assert r.returncode == 1 and "select_beams40 (no sweep.json)" in r.stderr  # a sweep that never started
