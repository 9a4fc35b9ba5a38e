"""Whether ``keys.host_keys`` (keys made on the CPU device) gives the default device's keys, bit for bit: the splits
of ``PRNGKey(s)`` into 10 and the fold-ins of ``PRNGKey(s)`` with 0-9, seeds 0-9; prints one JSON line.

    python experiments/host_keys_check.py
"""
import json

import jax
import jax.numpy as jnp
import numpy as np

from rsprior_jax.keys import host_keys

same = []
for s in range(10):
    def split(s=s):
        return jax.random.split(jax.random.PRNGKey(s), 10)

    def folded(s=s):
        return jnp.stack([jax.random.fold_in(jax.random.PRNGKey(s), i) for i in range(10)])

    for make in (split, folded):
        same.append(bool(np.array_equal(np.asarray(make()), host_keys(make))))
print(json.dumps({"default_device": str(jax.devices()[0]), "checks": len(same), "all_same": all(same)}))
