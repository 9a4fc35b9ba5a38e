"""rsprior_jax: state representation learning with reward-shaped priors + Double DQN, in JAX/MJX."""

import sys as _sys

__version__ = "0.1.0"

# mujoco.mjx.warp prints "Failed to import warp: ..." / "Failed to import mujoco_warp: ..." to
# stdout when its optional GPU backend (NVIDIA Warp) is absent, which it always is here: the
# package never uses that backend. Only that module's import is wrapped, only those two lines
# are dropped, and only when it is first imported after this package.
_MJX_WARP = "mujoco.mjx.warp"
_MJX_WARP_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _QuietLoader:
    """A loader that runs the real one with stdout captured, and passes on what is not the noise."""

    def __init__(self, loader):
        self._loader = loader

    def __getattr__(self, name):  # resources, get_code, ... of the real loader
        return getattr(self._loader, name)

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module):
        import contextlib
        import io

        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                self._loader.exec_module(module)
        finally:
            kept = [line for line in buf.getvalue().splitlines(True) if not line.startswith(_MJX_WARP_NOISE)]
            _sys.stdout.write("".join(kept))


class _QuietMjxWarp:
    """Meta path finder for ``mujoco.mjx.warp`` alone: its spec with ``_QuietLoader``."""

    @staticmethod
    def find_spec(name, path=None, target=None):
        if name != _MJX_WARP:
            return None
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec(name, path, target)
        if spec is not None and spec.loader is not None:
            spec.loader = _QuietLoader(spec.loader)
        return spec


if _MJX_WARP not in _sys.modules and not any(isinstance(f, _QuietMjxWarp) for f in _sys.meta_path):
    _sys.meta_path.insert(0, _QuietMjxWarp())


def enable_compile_cache():
    """Use JAX's persistent compilation cache ($RSPRIOR_JAX_CACHE, default ~/.cache/rsprior_jax/xla) for
    programs that take at least 1 s to compile ($JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS, if set, instead)."""
    import os

    import jax

    cache = os.environ.get("RSPRIOR_JAX_CACHE", os.path.expanduser("~/.cache/rsprior_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", cache)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:  # JAX has read it; the user's choice stands
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
