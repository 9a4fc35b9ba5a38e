"""Time orbax's save of the default preset's 10-run RunState (as the runner saves it), twice: its replay as init
makes it (empty, zeros) with --empty, else filled with random contents (a stand-in for a full replay)."""
import os
import shutil
import sys
import time

import jax
import numpy as np
import orbax.checkpoint as ocp

from rsprior_jax import config as C
from rsprior_jax.config import preset
from rsprior_jax.train import init_args, make_train

cfg = preset("default").replace(num_seeds=10)
tr = make_train(cfg)
runs = tr.init(*init_args(cfg, C.preset_hypers("default"), 0))
jax.block_until_ready(runs)
if "--empty" not in sys.argv:
    rng = np.random.default_rng(0)

    def fill(x):
        x = np.asarray(x)
        if x.size < 1e6:
            return x
        return (rng.integers(0, 255, x.shape, dtype=np.uint8) if x.dtype == np.uint8
                else rng.random(x.shape, dtype=np.float32) * 3.5).astype(x.dtype)

    runs = jax.tree_util.tree_map(lambda x: jax.numpy.asarray(fill(x)), runs)
    jax.block_until_ready(runs)
    print("filled", flush=True)
for rep in range(2):
    d = f"/tmp/ckpt_t{rep}"
    shutil.rmtree(d, ignore_errors=True)
    m = ocp.CheckpointManager(d, options=ocp.CheckpointManagerOptions(max_to_keep=3, create=True))
    t = time.perf_counter()
    m.save(1, args=ocp.args.StandardSave(runs), force=True)
    t1 = time.perf_counter() - t
    m.wait_until_finished()
    t2 = time.perf_counter() - t
    size = sum(os.path.getsize(os.path.join(a, f)) for a, _, fs in os.walk(d) for f in fs) / 1e6
    print(f"save call {t1:.2f} s, finished {t2:.2f} s, on disk {size:.0f} MB", flush=True)
    shutil.rmtree(d)
