import time, sys, jax, json
from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.train import init_args, make_train
out=[]
for runs in [10, 48, 10, 48]:
    base,_=O.build("default", set=[]); config=base.replace(num_seeds=runs)
    t=time.perf_counter(); tr=make_train(config); mk=time.perf_counter()-t
    shapes=jax.eval_shape(tr.init,*init_args(config,C.hypers(),0))
    t=time.perf_counter(); traced=tr.chunk.trace(shapes); ts=time.perf_counter()-t
    t=time.perf_counter(); low=traced.lower(); ls=time.perf_counter()-t
    print(json.dumps(dict(package=sys.argv[1], runs=runs, make_s=mk, trace_s=ts, lower_s=ls, text=len(low.as_text()))), flush=True)
