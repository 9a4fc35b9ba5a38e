#!/usr/bin/env bash
# One GPU (one call, under 10 minutes): State-Net updates of many runs, state_update_mode map vs vmap vs
# coalesce side by side in one process (bench --sections state_update): one update event's parts (one run,
# the cached-state refresh, R runs in turn and at once), then the same short training (through the first two
# State-Net updates) under each mode, amortised env-steps/s. SETS (;-separated --set lists) replaces the list;
# REPEATS the timed repeats (default 2). Each set is one bench call of at most LIMIT seconds (default 280).
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start state_update  # results: $OUT/state_update.tgz
IFS=';' read -ra sets <<< "${SETS:-num_seeds=3 conv_impl=patches;num_seeds=48 conv_impl=patches}"
for set in "${sets[@]}"; do
  tag=$(echo "$set" | tr ' =' '_-')
  timeout "${LIMIT:-280}" python -m rsprior_jax.bench --sections state_update --repeats "${REPEATS:-2}" --set $set \
    --json "$OUT/bench_state_update_$tag.json" 2> "$OUT/bench_state_update_$tag.err" | tee "$OUT/bench_state_update_$tag.txt"
done
