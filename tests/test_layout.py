"""Dependency arrows point one way: the core and the analysis never import the drivers."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module, forbidden", [
    ("rsprior_jax.train", ("rsprior_jax.drivers", "rsprior_jax.rundir", "rsprior_jax.analysis")),
    ("rsprior_jax.acting", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.state_learning", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.schedule", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.q_learning", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.state_updates", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.update_diagnostics", ("rsprior_jax.drivers", "rsprior_jax.train")),
    ("rsprior_jax.policy", ("rsprior_jax.drivers", "rsprior_jax.train", "rsprior_jax.envs")),
    ("rsprior_jax.analysis", ("rsprior_jax.drivers", "rsprior_jax.train", "rsprior_jax.rundir", "jax")),
    ("rsprior_jax.rundir", ("rsprior_jax.drivers",)),
])
def test_imports_point_one_way(module, forbidden):
    code = (f"import sys, {module}; bad = [m for m in sys.modules if m.split('.')[0] in ('rsprior_jax', 'jax') and "
            f"any(m == f or m.startswith(f + '.') for f in {forbidden!r})]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]"
