#!/usr/bin/env bash
# One GPU: `make train SEEDS=10` (the default preset, env1; PRESET, SEEDS: others), twice back to back, each timed
# by /usr/bin/time: cold (an empty compile cache of its own) and warm (the first one's cache). EXTRA: more arguments for train
# (e.g. "--set state_update_mode=map conv_impl=lax", the defaults before 2026-12-22). Logs and each run's eval.json
# and metrics.csv are archived as $OUT/train.tgz; the two runs' results say whether the same command repeats.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start train
export RSPRIOR_JAX_CACHE=$(mktemp -d)  # cold: nothing compiled yet in this cache
for run in cold warm; do
  /usr/bin/time -f "wall %e s" timeout "${LIMIT_TRAIN:-280}" python -m rsprior_jax train --env env1 \
    --preset "${PRESET:-default}" --seeds "${SEEDS:-10}" --out "/tmp/train_$run" --overwrite ${EXTRA:-} > "$OUT/train_$run.log" 2>&1
  tail -n 1 "$OUT/train_$run.log"
  cp "/tmp/train_$run/eval.json" "$OUT/eval_$run.json" 2>/dev/null
  cp "/tmp/train_$run/metrics.csv" "$OUT/metrics_$run.csv" 2>/dev/null
done
