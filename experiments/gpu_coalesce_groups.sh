#!/usr/bin/env bash
# One GPU: `coalesce` with its release computing only the waiting runs, G at a time (COALESCE_GROUPS, default "8 4 0";
# 0: every run, the release as first built), all with conv_impl="slices", beside `map` with `lax` (the GPU default
# until 2026-12-22): step 1 of gpu_perf.sh per variant, 24 runs (RUNS), one training each (REPEATS), the trainings only (NO_PARTS). Each variant
# is its own process, one after another; results: $OUT/<variant>/perf.tgz. About 80 s per variant on an H200; at
# most LIMIT_STATE (125 s) each, so the four fit the device's 600 s per command.
set -u
HERE=$(dirname "$0")
ROOT=${OUT:-results/gpu}
# The order: `map` with `lax` first, then the groups (G=0 last by default), so a call cut short keeps `map` with `lax` and
# G=8 side by side. SET= : no caller's SET leaks in.
variants=("CONV=lax MODES=map SET=")
for g in ${COALESCE_GROUPS:-8 4 0}; do variants+=("CONV=slices MODES=coalesce SET=coalesce_group=$g"); done
for v in "${variants[@]}"; do
  name=$(echo "$v" | tr -c 'A-Za-z0-9\n' _)
  echo "== $v" >&2
  env $v OUT="$ROOT/$name" STEPS=1 RUNS="${RUNS:-24}" REPEATS="${REPEATS:-1}" NO_PARTS=1 \
    LIMIT_STATE="${LIMIT_STATE:-125}" bash "$HERE/gpu_perf.sh"
done
