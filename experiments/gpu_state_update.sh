#!/usr/bin/env bash
# One GPU (one call, under 10 minutes): where a State-Net update event's time goes.
set -u
DEST=${OUT:-results/gpu}
OUT=$(mktemp -d)/state_update  # the device returns few files per call: all of them archived at the end
mkdir -p "$OUT" "$DEST"
trap 'tar czf "$DEST/state_update.tgz" -C "$(dirname "$OUT")" state_update' EXIT
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
# One State-Net update event, its parts apart: 3 runs (default) and 24 runs (a sweep chunk),
# nn.Conv and patches @ kernel in the gradient steps; the cached-state refresh in passes of
# 4096 (default) and of 256 (before).
for set in "num_seeds=3" "num_seeds=24" "num_seeds=3 conv_impl=patches" "num_seeds=24 conv_impl=patches" \
           "num_seeds=3 refresh_batch_size=256"; do
  tag=$(echo "$set" | tr ' =' '_-')
  timeout 100 python -m rsprior_jax.bench --sections state_update --repeats 3 --set $set \
    --json "$OUT/bench_state_update_$tag.json" 2> "$OUT/bench_state_update_$tag.err" | tee "$OUT/bench_state_update_$tag.txt"
done
