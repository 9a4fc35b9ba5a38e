#!/usr/bin/env bash
# One GPU: the 16-point x 3-seed weight sweep on env1 (default preset); the sweep folder
# (grid/), its log and the GPU's name are archived as $OUT/sweep.tgz.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start sweep
/usr/bin/time -f "%e s wall" timeout ${SWEEP_TIMEOUT:-560} python -m rsprior_jax.sweep --env env1 --seeds 3 --out "$OUT/grid" \
  --no-progress --overwrite "$@" \
  --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' \
  2> "$OUT/sweep.err" | tee "$OUT/sweep.txt"
rm -rf "$OUT/grid/inflight"  # a stopped chunk's state (replay included) is too big to bring back
