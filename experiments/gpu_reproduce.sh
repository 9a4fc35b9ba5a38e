#!/usr/bin/env bash
# The reproduction on one GPU (default preset: 1200 episodes x 3 seeds per experiment), in as
# many calls as the per-call limit needs: extra arguments go to reproduce (e.g. --studies
# priors,baselines). The report goes to reports/ and the run folders to runs/reproduce. A call
# is stopped with SIGINT before the 10-minute limit (the run in flight then checkpoints);
# finished runs whose analyses are recorded lose their checkpoints (--drop-checkpoints), and
# reports/ plus runs/reproduce without any checkpoints are archived as $OUT/reproduce.tgz.
# Unpack it in the repository (tar xzf reproduce.tgz) and carry runs/reproduce into the next
# call: finished runs are skipped and recorded analyses kept (a run that was stopped restarts,
# its checkpoint is not carried); a last call with every study writes the whole report.
set -u
OUT=${OUT:-.}
mkdir -p "$OUT" runs/reproduce
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
timeout -s INT "${REPRODUCE_TIMEOUT:-540}" python -m rsprior_jax.reproduce --out reports --runs-dir runs/reproduce \
  --no-progress --drop-checkpoints "$@" > /tmp/reproduce_log.txt 2> /tmp/reproduce_err.txt
rc=$?
tail -n 30 /tmp/reproduce_log.txt; tail -n 8 /tmp/reproduce_err.txt
cp /tmp/reproduce_log.txt reports/log.txt
tar czf "$OUT/reproduce.tgz" --exclude='*/checkpoints' reports runs/reproduce
du -sh "$OUT/reproduce.tgz"
exit $rc
