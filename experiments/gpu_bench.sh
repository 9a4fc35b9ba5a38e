#!/usr/bin/env bash
# One GPU, the benchmarks: env-only (step_batch vs vmap(step)), the training benchmark
# (default preset; one run alone; the sequential training baseline), and the training step
# without cached states and with per-run State-Net updates (the "before" row; a shorter
# episode budget, as only its steady rate is compared), and a profile of one chunk without and one with
# a State-Net update. Results archived as $OUT/bench.tgz.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start bench  # results: $OUT/bench.tgz
timeout 200 python -m rsprior_jax.bench --sections env --physics kinematic --step batch,vmap --batch-sizes 4096,16384 \
  --json "$OUT/bench_env.json" 2> "$OUT/bench_env.err" | tee "$OUT/bench_env.txt"
timeout 260 python -m rsprior_jax.bench --sections train,runs,seq_train --runs 1 --seq-train-steps 200 \
  --json "$OUT/bench_train.json" 2> "$OUT/bench_train.err" | tee "$OUT/bench_train.txt"
timeout 120 python -m rsprior_jax.bench --sections train --episodes 300 --set cache_features=false state_update_mode=map \
  --json "$OUT/bench_train_before.json" 2> "$OUT/bench_train_before.err" | tee "$OUT/bench_train_before.txt"
# The profile: one default-preset chunk without and one with a State-Net update, kernels ranked (BENCHMARKS.md);
# the traces stay on the device (too big to return), their rankings are in the JSON.
timeout 150 python -m rsprior_jax.bench --sections profile --profile-dir /tmp/bench_profile \
  --json "$OUT/bench_profile.json" 2> "$OUT/bench_profile.err" | tee "$OUT/bench_profile.txt"
