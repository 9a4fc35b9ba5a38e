"""rsprior_jax: state representation learning with reward-shaped priors + Double DQN, in JAX/MJX."""

__version__ = "0.1.0"


def enable_compile_cache():
    """Use JAX's persistent compilation cache ($RSPRIOR_JAX_CACHE, default ~/.cache/rsprior_jax/xla)."""
    import os

    import jax

    cache = os.environ.get("RSPRIOR_JAX_CACHE", os.path.expanduser("~/.cache/rsprior_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
