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
