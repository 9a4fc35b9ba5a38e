#!/usr/bin/env bash
# The whole reproduction on one GPU (default preset: 1200 episodes x 3 seeds per experiment).
# Report into /tmp/reports, archived as $OUT/reports.tgz (the device returns few files per
# call); run folders under /tmp (checkpoints hold the replay). Extra arguments go to
# reproduce, e.g. --studies priors,baselines.
set -u
OUT=${OUT:-.}
mkdir -p "$OUT"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
python -m rsprior_jax.reproduce --out /tmp/reports --runs-dir /tmp/reproduce_runs --no-progress "$@" \
  > /tmp/reports_log.txt 2> /tmp/reports_err.txt
tail -n 30 /tmp/reports_log.txt; tail -n 8 /tmp/reports_err.txt
cp /tmp/reports_log.txt /tmp/reports/log.txt
tar czf "$OUT/reports.tgz" -C /tmp reports
