#!/usr/bin/env bash
# One GPU: the training chunk's cold compile and its optimised module, per copy of the package. RUNS: "LABEL=PKG ..."
# in order, PKG "." for this checkout or a folder holding another copy of the package (rsprior_jax/); each entry is
# one process of experiments/cpu_compile_runs.py (the chunk lowered on eval_shape and compiled, no persistent compile
# cache, so each compile is cold; its name is the CPU's, the script runs on any backend), and the first entry of each
# PKG also keeps its compiled module and counts it with experiments/hlo_sources.py (both scripts from this checkout,
# the package from PKG). NRUNS: vmapped runs (default 10); PRESET (default default); SET: --set items; LIMIT: each
# process's time limit (default 150 s); TAG: the archive's name (default compile_pairs). The files of every process
# are archived as $OUT/$TAG.tgz after it.
#   RUNS="o1=$PWD/build/pkg_o n1=. n2=. o2=$PWD/build/pkg_o" bash experiments/gpu_compile_pairs.sh
set -u
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
source "$here/gpu_start.sh"
gpu_start "${TAG:-compile_pairs}"
seen=" "
for pair in ${RUNS:-before=. after=.}; do
  label=${pair%%=*} pkg=${pair#*=}
  [ "$pkg" = . ] && pkg=$repo
  (
    cd "$pkg" && export PYTHONPATH="$pkg:${PYTHONPATH:-}"
    python -c "import rsprior_jax; print('package', rsprior_jax.__file__)" > "$OUT/compile_$label.txt"
    timeout "${LIMIT:-150}" python "$here/cpu_compile_runs.py" --runs "${NRUNS:-10}" --preset "${PRESET:-default}" \
      ${SET:+--set $SET} --out "$OUT/compile_$label.json" >> "$OUT/compile_$label.txt" 2>&1
  )
  tail -n 1 "$OUT/compile_$label.txt"
  case "$seen" in *" $pkg "*) ;; *)
    seen="$seen$pkg "
    (
      cd "$pkg" && export PYTHONPATH="$pkg:${PYTHONPATH:-}"
      mkdir -p experiments_here && cp "$here/hlo_sources.py" "$here/hlo_lookup.py" experiments_here/  # its --preset imports from its parent
      timeout "${LIMIT:-150}" python experiments_here/hlo_sources.py --preset "${PRESET:-default}" --runs "${NRUNS:-10}" \
        ${SET:+--set $SET} --save-module "$OUT/module_$label.txt.gz" --out "$OUT/sources_$label.json" \
        > "$OUT/sources_$label.txt" 2>&1
      rm -rf experiments_here
    )
    head -n 1 "$OUT/sources_$label.txt"
  ;; esac
  eval "$ARCHIVE"
done
