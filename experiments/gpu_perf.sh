#!/usr/bin/env bash
# One GPU, one call (under 10 minutes): the measurements of the performance targets (BENCHMARKS.md),
# each a bench process of its own, one after another so none shares the card with another:
#   1. State-Net updates of RUNS runs (default 24; default preset, conv_impl=patches): map vs vmap vs coalesce,
#      side by side in one process (bench --sections state_update), trainings of 160 episodes (2 updates);
#   2. env stepping, raycast="boxes" vs "mjx", side by side (experiments/cpu_boxcast_bench.py);
#   3. the training benchmark: default preset, one run alone, the sequential training baseline;
#   4. the profile of one chunk without and one with a State-Net update.
# STEPS (default "1 2 3 4") picks the steps. Results archived as $OUT/perf.tgz.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start perf  # results: $OUT/perf.tgz
HERE=$(dirname "$0")
step() {  # step TAG LIMIT_S COMMAND...: stdout to TAG.txt (and the log), stderr to TAG.err
  local tag=$1 limit=$2; shift 2
  /usr/bin/time -f "$tag %e s wall" timeout "$limit" "$@" 2> "$OUT/$tag.err" | tee "$OUT/$tag.txt"
  tail -n 1 "$OUT/$tag.err"
}
for s in ${STEPS:-1 2 3 4}; do
  case $s in
    1) step "bench_state_update_${RUNS:-24}" "${LIMIT_STATE:-200}" python -m rsprior_jax.bench --sections state_update \
         --repeats 2 --episodes 160 --set "num_seeds=${RUNS:-24}" conv_impl=patches \
         --json "$OUT/bench_state_update_${RUNS:-24}.json" ;;
    2) step bench_boxcast "${LIMIT_BOX:-90}" python "$HERE/cpu_boxcast_bench.py" --sizes 4096,16384 \
         --out "$OUT/bench_boxcast.json" ;;
    3) step bench_train "${LIMIT_TRAIN:-150}" python -m rsprior_jax.bench --sections train,runs,seq_train --runs 1 \
         --seq-train-steps 200 --json "$OUT/bench_train.json" ;;
    4) step bench_profile "${LIMIT_PROFILE:-120}" python -m rsprior_jax.bench --sections profile \
         --profile-dir /tmp/bench_profile --json "$OUT/bench_profile.json" ;;
  esac
done
