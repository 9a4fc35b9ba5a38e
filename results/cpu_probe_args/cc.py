import time, sys, jax, json
from rsprior_jax import config as C
from rsprior_jax import options as O
from rsprior_jax.train import init_args, make_train
runs=int(sys.argv[1])
base,_=O.build("default", set=[])
config=base.replace(num_seeds=runs)
tr=make_train(config)
shapes=jax.eval_shape(tr.init,*init_args(config,C.hypers(),0))
t=time.perf_counter(); low=tr.chunk.trace(shapes).lower(); ls=time.perf_counter()-t
n=len(low.as_text())
t=time.perf_counter(); low.compile(); cs=time.perf_counter()-t
print(json.dumps(dict(flag=jax.config.jax_use_simplified_jaxpr_constants, runs=runs, lower_s=ls, compile_s=cs, text=n)), flush=True)
