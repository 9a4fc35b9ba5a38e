#!/usr/bin/env bash
# CPU: the 48-run tiny sweep, the package before the bootstrap change (build/ceb5df6) against this checkout, one compile
# cache; a filling run of each, then before, after, after, before. Stamped logs and results.csv under $DEST.
set -u
DEST=$(mkdir -p "$1" && cd "$1" && pwd)
export RSPRIOR_JAX_CACHE=/tmp/cpu_cache_pairs
repo=/work/main
for pair in fill_before=build/ceb5df6 fill_after=. before1=build/ceb5df6 after1=. after2=. before2=build/ceb5df6; do
  label=${pair%%=*} pkg=${pair#*=}
  [ "$pkg" = . ] && pkg=$repo || pkg=$repo/$pkg
  (cd "$pkg" && PYTHONPATH="$pkg" /usr/bin/time -f "wall %e s" python $repo/experiments/stamp.py python -m rsprior_jax.sweep \
     --env env1 --preset tiny --seeds 3 --out /tmp/sw_$label --no-progress --overwrite \
     --grid 'w_temporal=1,3 w_proportionality=5,15 w_causality=5,15 w_repeatability=5,15 w_reg=3' > "$DEST/$label.log" 2>&1)
  head -1 "$DEST/$label.log" >/dev/null
  cp /tmp/sw_$label/results.csv "$DEST/$label.csv"
  tail -n 1 "$DEST/$label.log"
done
