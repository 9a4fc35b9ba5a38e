#!/usr/bin/env bash
# One GPU: hypotheses 7-9 of BENCHMARKS.md's section on copies in the training chunk. BEFORE: a folder holding the
# package before those changes (`git archive ccdce8e rsprior_jax experiments assets pyproject.toml | tar x -C DIR`),
# run from there. STEPS picks the steps (default "1 2 3"), each with its limit (LIMIT_*):
#   1. the default 10-run chunk's optimised module (experiments/hlo_lookup.py --save-module) and its copies by
#      computation (experiments/hlo_copies.py), this package;
#   2. the 48-run training of `bench --sections state_update` (coalesce, two trainings with parameter digests, no
#      parts) for BEFORE and this package, in the order of ORDER (default "before after after before"), every process
#      sharing one compile cache folder, so that the autotuner chooses once per fusion that both programs hold;
#   3. the profile of the 10-run chunk with its first release (`bench --sections profile`, its kernels listed in full)
#      and its gradient steps' kernels per step (experiments/profile_loop_kernels.py, 900 steps: three programs of 300).
# Results archived as $OUT/copies_check.tgz.
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start copies_check
HERE=$(cd "$(dirname "$0")" && pwd); ROOT=$(dirname "$HERE")
export RSPRIOR_JAX_CACHE=$(mktemp -d)  # one folder for every process of this call, empty at its start
for s in ${STEPS:-1 2 3}; do
  case $s in
    1) timeout "${LIMIT_HLO:-150}" python "$HERE/hlo_lookup.py" --names copy.1 --out "$OUT/hlo_lookup.json" \
         --save-module "$OUT/chunk_module.txt.gz" > "$OUT/hlo_lookup.txt" 2>&1
       python "$HERE/hlo_copies.py" "$OUT/chunk_module.txt.gz" --out "$OUT/hlo_copies.json" | head -n 12 ;;
    2) for pkg in ${ORDER:-before after after before}; do
         dir=$ROOT; [ "$pkg" = before ] && dir=${BEFORE:?BEFORE: the folder of the package before the changes}
         n=$((${n:-0} + 1)); tag="train48_${pkg}_$n"
         (cd "$dir" && PYTHONPATH="$dir${PYTHONPATH:+:$PYTHONPATH}" /usr/bin/time -f "$tag %e s wall" \
            timeout "${LIMIT_TRAIN:-140}" python -m rsprior_jax.bench --sections state_update --repeats 2 --episodes 160 \
            --modes coalesce --no-update-parts --set num_seeds=48 --json "$OUT/$tag.json" > "$OUT/$tag.txt" 2> "$OUT/$tag.err" < /dev/null)
         tail -n 2 "$OUT/$tag.err"
       done ;;
    3) timeout "${LIMIT_PROFILE:-180}" python -m rsprior_jax.bench --sections profile --profile-dir /tmp/bench_profile \
         --profile-top 400 --json "$OUT/bench_profile.json" > "$OUT/bench_profile.txt" 2> "$OUT/bench_profile.err"
       python "$HERE/profile_loop_kernels.py" "$OUT/bench_profile.json" --steps 900 --out "$OUT/loop_kernels.json" ;;
    *) echo "unknown step $s (steps: 1-3)" >&2; exit 2 ;;
  esac
done
