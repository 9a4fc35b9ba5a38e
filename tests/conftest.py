"""Shared test setup: a persistent XLA cache so repeated compiles of one program are cheap."""

import os
import tempfile

import jax

_CACHE = os.environ.get("RSPRIOR_JAX_TEST_CACHE", os.path.join(tempfile.gettempdir(), "rsprior_jax_test_xla"))
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
