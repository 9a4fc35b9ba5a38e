"""``python -m rsprior_jax.bench``: the command of ``rsprior_jax.drivers.bench``."""

from rsprior_jax.drivers.bench import *  # noqa: F401,F403
from rsprior_jax.drivers.bench import main

if __name__ == "__main__":
    main()
