#!/usr/bin/env bash
# The whole reproduction on one GPU (default preset: 1200 episodes x 3 seeds per experiment).
# Report into $OUT (default reports/), run folders under /tmp (checkpoints hold the replay).
set -u
OUT=${OUT:-reports}
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
python -m rsprior_jax.reproduce --out "$OUT" --runs-dir /tmp/reproduce_runs --no-progress "$@"
# The device returns few files per call: the report as one archive beside it.
tar czf "$OUT.tgz" "$OUT"
