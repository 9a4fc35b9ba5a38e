#!/usr/bin/env bash
# One GPU: the 16-point x 3-seed weight sweep on env1 (default preset), into $OUT/sweep.
set -u
OUT=${OUT:-results/gpu}
mkdir -p "$OUT"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
/usr/bin/time -f "%e s wall" timeout ${SWEEP_TIMEOUT:-560} python -m rsprior_jax.sweep --env env1 --seeds 3 --out "$OUT/sweep" \
  --no-progress --overwrite "$@" \
  --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' \
  2> "$OUT/sweep.err" | tee "$OUT/sweep.txt"
rm -rf "$OUT/sweep/inflight"
# The device returns few files per call: the whole folder as one archive.
tar czf "$OUT/sweep.tgz" -C "$OUT" sweep && rm -rf "$OUT/sweep/runs"
