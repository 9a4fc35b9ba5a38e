"""``python -m rsprior_jax.sweep``: the command of ``rsprior_jax.drivers.sweep``."""

from rsprior_jax.__main__ import finish
from rsprior_jax.drivers.sweep import *  # noqa: F401,F403
from rsprior_jax.drivers.sweep import main

if __name__ == "__main__":
    finish(main())
