#!/usr/bin/env bash
# The closing report of a finished 48-run tiny sweep (the 16-point x 3-seed env1 grid, --episodes 60, on this CPU),
# written again by rerunning the sweep's command on its folder (every run done: the report alone), for this checkout
# ("new") and the commit before the change ("old", from git stash), alternated; the sweep's own count of each and
# the report files of each, compared byte for byte.
set -u
export RSPRIOR_JAX_CACHE=/tmp/xc_cpu
cmd() {
  python -m rsprior_jax.sweep --preset tiny --env env1 --seeds 3 --episodes 60 --out /tmp/sw_tiny --no-progress \
    --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' | grep "sweep folder"
}
for i in 1 2 3; do
  echo "new $i: $(cmd)"; cp /tmp/sw_tiny/points.csv /tmp/points_new.csv; cp /tmp/sw_tiny/summary.md /tmp/summary_new.md
  git stash -q; echo "old $i: $(cmd)"; cp /tmp/sw_tiny/points.csv /tmp/points_old.csv
  cp /tmp/sw_tiny/summary.md /tmp/summary_old.md; git stash pop -q
  cmp /tmp/points_new.csv /tmp/points_old.csv && cmp /tmp/summary_new.md /tmp/summary_old.md && echo "pair $i: same points.csv and summary.md"
done
