#!/usr/bin/env bash
# A warm `train` of the default preset (10 seeds, --episodes 16) on this CPU, the probe set kept on disk ("new", this
# checkout) against the commit before it ("old", git stash), on one compile cache that holds both packages' programs:
# a new process first fills it with the new package's kept programs and probe set (not counted), then old, new, new,
# old. Each log stamped (experiments/stamp.py) with JAX_LOG_COMPILES=1; the timelines by experiments/train_timeline.py.
set -u
export RSPRIOR_JAX_CACHE=/tmp/xc_cpu JAX_LOG_COMPILES=1
out=results/cpu_kept_probe
run() {
  /usr/bin/time -f "wall %e s" python experiments/stamp.py python -m rsprior_jax train --env env1 --preset default \
    --seeds 10 --episodes 16 --out /tmp/tr_pair --overwrite > "$out/$1.log" 2>&1
  cp /tmp/tr_pair/metrics.csv "$out/$1_metrics.csv"; cp /tmp/tr_pair/eval.json "$out/$1_eval.json"
}
run 0_fill_new
for label in 1_old 2_new 3_new 4_old; do
  case $label in *old) git stash -q; run "$label"; git stash pop -q ;; *) run "$label" ;; esac
done
python experiments/train_timeline.py $out/{1_old,2_new,3_new,4_old}.log > $out/timeline.json
gzip -f $out/*.log
