"""Keys made on the host: ``host_keys``."""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np


def host_keys(make_keys: Callable[[], jax.Array]) -> np.ndarray:
    """``make_keys()`` computed on the CPU device, as a host array. A process's keys are a few small integer
    programs; on a GPU each is a compile through LLVM and ptxas before the first chunk, on the CPU one of
    milliseconds. Threefry is integer arithmetic, so the keys are the same bits on every backend. Where JAX has no CPU
    backend (``JAX_PLATFORMS`` without it) they are made on the default device."""
    try:
        cpu = jax.devices("cpu")[0]
    except RuntimeError:
        cpu = None
    with jax.default_device(cpu):
        return np.asarray(make_keys())
