#!/usr/bin/env bash
# One GPU: the 16-point x 3-seed env1 sweep (the grid of experiments/gpu_sweep.sh), several processes back to back on one
# compile cache, each timed by /usr/bin/time and each output line stamped with the seconds since its process started
# (experiments/stamp.py). RUNS: "LABEL=PKG ..." in order, PKG "." for this checkout or a folder holding another copy
# of the package (rsprior_jax/) to run from that folder. SWEEP_ARGS: more sweep arguments (e.g. "--episodes 300");
# LIMIT_SWEEP: each process's time limit (default 400 s); RSPRIOR_JAX_CACHE: the shared compile cache (default a fresh,
# empty folder, so the first process compiles cold); TAG: the archive's name (default sweeps); ARGS_<LABEL>: more
# sweep arguments of the processes of that label alone (e.g. ARGS_w150="--set coalesce_wait_steps=150"); ENV_<LABEL>:
# environment assignments for those processes alone (e.g. ENV_e1="CUDA_MODULE_LOADING=EAGER"). Each
# process's log, results.csv and timeline/ (as LABEL_timeline) are archived as $OUT/$TAG.tgz after every process.
set -u
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
[ -z "${RSPRIOR_JAX_CACHE:-}" ] && export RSPRIOR_JAX_CACHE=$(mktemp -d)
source "$here/gpu_start.sh"
gpu_start "${TAG:-sweeps}"
echo "cache $RSPRIOR_JAX_CACHE" | tee -a "$OUT/gpu.txt"
for pair in ${RUNS:-before=. after=.}; do
  label=${pair%%=*} pkg=${pair#*=}
  own="ARGS_${label//[^A-Za-z0-9_]/_}"; own=${!own:-}
  envs="ENV_${label//[^A-Za-z0-9_]/_}"; envs=${!envs:-}
  [ "$pkg" = . ] && pkg=$repo
  (
    # python -m puts the working folder first on sys.path, so a run of another copy starts in its folder
    cd "$pkg" && export PYTHONPATH="$pkg:${PYTHONPATH:-}"
    python -c "import rsprior_jax; print('package', rsprior_jax.__file__)" > "$OUT/$label.log"
    [ -n "$envs" ] && echo "env $envs" >> "$OUT/$label.log"
    env $envs /usr/bin/time -f "wall %e s" python "$here/stamp.py" timeout "${LIMIT_SWEEP:-400}" python -m rsprior_jax.sweep \
      --env env1 --seeds 3 --out "/tmp/sweep_$label" --no-progress --overwrite ${SWEEP_ARGS:-} $own \
      --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' \
      >> "$OUT/$label.log" 2>&1
  )
  tail -n 2 "$OUT/$label.log"
  cp "/tmp/sweep_$label/results.csv" "$OUT/$label.csv" 2>/dev/null
  cp -r "/tmp/sweep_$label/timeline" "$OUT/${label}_timeline" 2>/dev/null
  eval "$ARCHIVE"
done
