"""Wall time of a default-preset train (10 seeds, 48 episodes: all before the first State-Net update) with a timed
checkpoint after every chunk that ends 5 s or more after the last one (each holds the whole replay, 5.8 GB), run
from the package on sys.path; prints one JSON line.

    python timed_saves.py OUT_FOLDER
"""
import json
import os
import sys
import time

from rsprior_jax import config as C
from rsprior_jax.drivers import runner

out = sys.argv[1]
cfg = C.preset("default", num_seeds=10, episodes=48)
t = time.perf_counter()
summary = runner.train(cfg, C.hypers(), out, seed=0, overwrite=True, progress=False, checkpoint_every_s=5.0,
                       log=lambda *_: None)
wall = time.perf_counter() - t
timing = open(os.path.join(out, "timing.csv")).read().splitlines()[1:]
chunk_s = sum(float(r.split(",")[2]) for r in timing)
print(json.dumps(dict(package=runner.__file__, wall_s=round(wall, 2), chunks=len(timing), chunk_s=round(chunk_s, 2),
                      checkpoints=sorted(os.listdir(os.path.join(out, "checkpoints"))),
                      eval_success=summary["eval_success"])))
