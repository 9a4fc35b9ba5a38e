#!/usr/bin/env bash
# The reproduction on one GPU (default preset: 1200 episodes x 3 seeds per experiment), in as
# many calls as the per-call limit needs: extra arguments go to reproduce (e.g. --studies
# priors,baselines). The report goes to reports/ and the run folders to runs/reproduce; after
# the call the runs' checkpoints are dropped and both folders are archived as
# $OUT/reproduce.tgz (the device returns few files per call). Unpack it in the repository
# (tar xzf reproduce.tgz) and carry runs/reproduce into the next call: finished runs are then
# skipped and kept analyses reused, and a last call with every study writes the whole report.
set -u
OUT=${OUT:-.}
mkdir -p "$OUT" runs/reproduce
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
python -m rsprior_jax.reproduce --out reports --runs-dir runs/reproduce --no-progress "$@" \
  > /tmp/reproduce_log.txt 2> /tmp/reproduce_err.txt
tail -n 30 /tmp/reproduce_log.txt; tail -n 8 /tmp/reproduce_err.txt
cp /tmp/reproduce_log.txt reports/log.txt
rm -rf runs/reproduce/*/checkpoints
tar czf "$OUT/reproduce.tgz" reports runs/reproduce
du -sh runs/reproduce "$OUT/reproduce.tgz"
