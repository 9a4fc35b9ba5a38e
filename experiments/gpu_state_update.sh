#!/usr/bin/env bash
# One GPU (one call, under 10 minutes): where a State-Net update event's time goes.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start state_update  # results: $OUT/state_update.tgz
# One State-Net update event, its parts apart: 3 runs (default) and 24 runs (a sweep chunk),
# nn.Conv and patches @ kernel in the gradient steps; the cached-state refresh in passes of
# 4096 (default) and of 256 (before). SETS (;-separated) replaces the list.
IFS=';' read -ra sets <<< "${SETS:-num_seeds=3;num_seeds=24;num_seeds=3 conv_impl=patches;num_seeds=24 conv_impl=patches;num_seeds=3 refresh_batch_size=256}"
for set in "${sets[@]}"; do
  tag=$(echo "$set" | tr ' =' '_-')
  timeout 100 python -m rsprior_jax.bench --sections state_update --repeats 3 --set $set \
    --json "$OUT/bench_state_update_$tag.json" 2> "$OUT/bench_state_update_$tag.err" | tee "$OUT/bench_state_update_$tag.txt"
done
