"""``python -m rsprior_jax.sweep``: the command of ``rsprior_jax.drivers.sweep``."""

import sys

from rsprior_jax.drivers.sweep import *  # noqa: F401,F403
from rsprior_jax.drivers.sweep import main

if __name__ == "__main__":
    sys.exit(main())
