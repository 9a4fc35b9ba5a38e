#!/usr/bin/env bash
# One GPU, the benchmarks: env-only (step_batch vs vmap(step)), the training benchmark
# (default preset; one run alone; the sequential training baseline), and the training step
# without cached states and with per-run State-Net updates (the "before" row; a shorter
# episode budget, as only its steady rate is compared). Results into $OUT as they come.
set -u
OUT=${OUT:-results/gpu}
mkdir -p "$OUT"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
timeout 200 python -m rsprior_jax.bench --sections env --physics kinematic --step batch,vmap --batch-sizes 4096,16384 \
  --json "$OUT/bench_env.json" 2> "$OUT/bench_env.err" | tee "$OUT/bench_env.txt"
timeout 260 python -m rsprior_jax.bench --sections train,runs,seq_train --runs 1 --seq-train-steps 200 \
  --json "$OUT/bench_train.json" 2> "$OUT/bench_train.err" | tee "$OUT/bench_train.txt"
timeout 120 python -m rsprior_jax.bench --sections train --episodes 300 --set cache_features=false state_update_mode=map \
  --json "$OUT/bench_train_before.json" 2> "$OUT/bench_train_before.err" | tee "$OUT/bench_train_before.txt"
# One State-Net update event, its parts apart: 3 runs (default) and 24 runs (a sweep chunk);
# the cached-state refresh in passes of 4096 (default) and of 256 (before).
for set in "num_seeds=3" "num_seeds=24" "num_seeds=3 refresh_batch_size=256"; do
  tag=$(echo "$set" | tr ' =' '_-')
  timeout 150 python -m rsprior_jax.bench --sections state_update --set $set \
    --json "$OUT/bench_state_update_$tag.json" 2> "$OUT/bench_state_update_$tag.err" | tee "$OUT/bench_state_update_$tag.txt"
done
