"""``python -m rsprior_jax.analyze``: the command of ``rsprior_jax.drivers.analyze``."""

import sys

from rsprior_jax.drivers.analyze import *  # noqa: F401,F403
from rsprior_jax.drivers.analyze import main

if __name__ == "__main__":
    sys.exit(main())
