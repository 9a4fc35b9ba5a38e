"""``python -m rsprior_jax.reproduce``: the command of ``rsprior_jax.drivers.reproduce``."""

import sys

from rsprior_jax.drivers.reproduce import *  # noqa: F401,F403
from rsprior_jax.drivers.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
