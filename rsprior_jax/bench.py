"""``python -m rsprior_jax.bench``: the command of ``rsprior_jax.drivers.bench``."""

import sys

from rsprior_jax.drivers.bench import *  # noqa: F401,F403
from rsprior_jax.drivers.bench import main

if __name__ == "__main__":
    try:
        main()
    except ValueError as e:  # bad input: one sentence, exit status 2, as every command
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        from rsprior_jax.__main__ import interrupted
        interrupted()
