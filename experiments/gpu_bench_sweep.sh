#!/usr/bin/env bash
# One GPU: a 16-point x 3-seed sweep on env1, then the benchmarks: env-only (step_batch vs
# vmap(step)), the training benchmark (default preset; one run alone; the sequential
# training baseline), and the training step without cached states and with per-run State-Net
# updates, for the before/after table. Results into $OUT, written as they come.
set -u
OUT=${OUT:-results/gpu}
mkdir -p "$OUT"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
/usr/bin/time -f "%e s wall" python -m rsprior_jax.sweep --env env1 --seeds 3 --out "$OUT/sweep" --no-progress --overwrite \
  --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' \
  2> "$OUT/sweep.err" | tee "$OUT/sweep.txt"
rm -rf "$OUT/sweep/inflight"
python -m rsprior_jax.bench --sections env --physics kinematic --step batch,vmap --batch-sizes 4096,16384 \
  --json "$OUT/bench_env.json" 2> "$OUT/bench_env.err" | tee "$OUT/bench_env.txt"
python -m rsprior_jax.bench --sections train,runs,seq_train --runs 1 --seq-train-steps 200 \
  --json "$OUT/bench_train.json" 2> "$OUT/bench_train.err" | tee "$OUT/bench_train.txt"
python -m rsprior_jax.bench --sections train --set cache_features=false state_update_mode=map \
  --json "$OUT/bench_train_before.json" 2> "$OUT/bench_train_before.err" | tee "$OUT/bench_train_before.txt"
