#!/usr/bin/env bash
# One GPU: `bench --sections state_update` (the coalesce training alone, two trainings, no update parts) of two
# packages side by side, each process an empty compile cache of its own (so `compile_s` is a cold compile). ORDER:
# the packages in order (default "after before before after"); "after" is this package, "before" the copy in BEFORE
# (a folder holding rsprior_jax/ and assets/, run from that folder, since `python -m` puts it first on sys.path).
# RUNS: the numbers of vmapped runs, each size its own ORDER (default "10"); EPISODES (default 160), LIMIT (seconds
# per process, default 140). Each process's JSON, stdout and stderr, stamped, are archived as $OUT/$TAG.tgz.
set -u
here=$(cd "$(dirname "$0")" && pwd); root=$(dirname "$here")
source "$here/gpu_start.sh"
gpu_start "${TAG:-bench_pairs}"
n=0
for runs in ${RUNS:-10}; do
  for pkg in ${ORDER:-after before before after}; do
    n=$((n + 1)); tag="${n}_${pkg}_${runs}"
    dir=$root; [ "$pkg" = before ] && dir=${BEFORE:?BEFORE: the folder of the package before the change}
    (cd "$dir" && export PYTHONPATH="$dir${PYTHONPATH:+:$PYTHONPATH}" RSPRIOR_JAX_CACHE=$(mktemp -d) && \
      /usr/bin/time -f "$tag %e s wall" python "$here/stamp.py" timeout "${LIMIT:-140}" python -m rsprior_jax.bench \
        --sections state_update --repeats 2 --episodes "${EPISODES:-160}" --modes coalesce --no-update-parts \
        --set "num_seeds=$runs" --json "$OUT/$tag.json" > "$OUT/$tag.log" 2>&1 < /dev/null)
    tail -n 1 "$OUT/$tag.log"
  done
done
