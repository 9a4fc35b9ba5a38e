import time, os, shutil, jax, numpy as np
import orbax.checkpoint as ocp
from rsprior_jax.config import preset
from rsprior_jax.train import make_train, init_args
from rsprior_jax import config as C
cfg = preset("default").replace(num_seeds=10)
tr = make_train(cfg)
runs = tr.init(*init_args(cfg, C.preset_hypers("default"), 0)); jax.block_until_ready(runs)
for rep in range(2):
    d = f"/tmp/ckpt_t{rep}"; shutil.rmtree(d, ignore_errors=True)
    m = ocp.CheckpointManager(d, options=ocp.CheckpointManagerOptions(max_to_keep=3, create=True))
    t = time.perf_counter(); m.save(1, args=ocp.args.StandardSave(runs), force=True); t1 = time.perf_counter() - t
    m.wait_until_finished(); t2 = time.perf_counter() - t
    print(f"save call {t1:.2f} s, finished {t2:.2f} s, on disk {sum(os.path.getsize(os.path.join(a,f)) for a,_,fs in os.walk(d) for f in fs)/1e6:.0f} MB", flush=True)
    shutil.rmtree(d)
