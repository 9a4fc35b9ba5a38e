"""experiments/train_timeline.py: the phases of a stamped train log, read from a log written as stamp.py writes it."""

import importlib.util
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_spec = importlib.util.spec_from_file_location("train_timeline", os.path.join(ROOT, "experiments", "train_timeline.py"))
T = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(T)

LOG = """\
    2.000 Compiling jit(chunk) with global shapes and types
   10.500 env1 episodes:   0%|          | 0/100 [00:00<?, ?ep/s]
   12.000 Finished XLA compilation of jit(chunk) in 9.250 sec
   14.500 env1 episodes:  20%|##        | 20/100 [00:04<00:16,  5.00ep/s, crash=0.98]
   15.000 env1 episodes:  50%|#####     | 50/100 [00:04<00:05,  9.00ep/s, crash=0.50]
   18.500 env1 episodes: 100%|##########| 100/100 [00:08<00:00, 12.00ep/s, crash=0.10]
   18.500 env1 episodes: 100%|##########| 100/100 [00:08<00:00, 12.00ep/s, crash=0.10]
   21.000 last 100 episodes: success 0.9
wall 23.50 s
"""


def test_the_phases_of_a_log():
    d = T.timeline(LOG.splitlines())
    assert d["chunk_lowered_s"] == 2.0 and d["chunk_compiled_s"] == 12.0 and d["chunk_xla_compile_s"] == 9.25
    assert d["first_update_s"] == 14.5 and d["first_update_episodes"] == 20 and d["bar_created_s"] == 10.5
    assert d["last_episode_s"] == 18.5 and d["last_line_s"] == 21.0 and d["wall_s"] == 23.5
    assert d["tail_s"] == 2.5 and d["exit_s"] == 2.5
    assert d["episodes_per_s_after_first_update"] == 20.0  # 80 episodes in 4 s


def test_a_log_stopped_before_its_end_has_no_tail():
    d = T.timeline(LOG.splitlines()[:4])
    assert d["first_update_s"] == 14.5
    assert "last_episode_s" not in d and "tail_s" not in d and "wall_s" not in d


def test_a_sweeps_chunk_timeline(tmp_path):
    """experiments/sweep_timeline.py: a sweep's timeline/ beside its log, split into chunks with and without
    State-Net updates."""
    import json
    import sys

    sys.path.insert(0, os.path.join(ROOT, "experiments"))
    try:
        spec = importlib.util.spec_from_file_location("sweep_timeline", os.path.join(ROOT, "experiments",
                                                                                     "sweep_timeline.py"))
        S = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(S)
    finally:
        sys.path.pop(0)
    folder = tmp_path / "a_timeline"
    folder.mkdir()
    (folder / "runs_00000.json").write_text(json.dumps({"chunks": [[2.5, 48], [0.1, 0], [0.3, 0], [0.9, 5]]}))
    (folder / "runs_00048.json").write_text(json.dumps({"chunks": [[0.2, 0]]}))
    (tmp_path / "a.log").write_text("    1.000 chunk 1/2: training runs 0..47\n")
    d = S.main([str(tmp_path / "a.log")])[str(tmp_path / "a.log")]
    assert d["chunk_started_s"] == 1.0
    t = d["timeline"]
    assert t["chunks"] == 5 and t["chunks_with_update"] == 2 and t["run_updates"] == 53
    assert t["seconds_with_update"] == 3.4 and t["seconds_without_update"] == 0.6
    assert t["chunk_without_update_median_s"] == 0.2 and t["updates_per_chunk_with_update"] == [48, 5]
    assert t["first_chunk_s"] == [2.5, 0.2]  # each chunk of runs' first: its program's compile or load
