#!/usr/bin/env bash
# `train` of PRESET (default tiny) on env1 (WHAT=sweep: a 2-point x 2-seed sweep instead, its results.csv compared without
# its wall-time columns), timed from the shell, each run with an empty compile cache of its own, in
# the order BEFORE, this checkout, this checkout, BEFORE (BEFORE: a folder holding another version's rsprior_jax and
# assets, e.g. `git archive <rev> rsprior_jax assets pyproject.toml | tar x -C /tmp/before`). Prints one line per run
# (which, seconds, the run's last line) and says whether each run's eval.json, metrics.csv and episodes.csv equal the
# first run's, byte for byte.
#   BEFORE=/tmp/before bash experiments/cpu_cold_train.sh > results/cpu_cold_train.txt
set -u
HERE=$(cd "$(dirname "$0")/.." && pwd)
i=0
for v in before after after before; do
  i=$((i + 1))
  if [ "$v" = before ]; then dir=$BEFORE; else dir=$HERE; fi
  cache=$(mktemp -d); out=$(mktemp -d)/run
  start=$(date +%s.%N)
  if [ "${WHAT:-train}" = sweep ]; then
    (cd "$dir" && RSPRIOR_JAX_CACHE=$cache python -m rsprior_jax.sweep --env env1 --preset "${PRESET:-tiny}" --seeds 2 \
      --grid w_causality=5,15 --out "$out" --no-progress > "$out.log" 2>&1)
    python -c "import csv, sys; r = list(csv.DictReader(open(sys.argv[1]))); w = csv.writer(open(sys.argv[2], 'w'))
keep = [k for k in r[0] if k not in ('chunk_wall_s', 'wall_s_per_run')]; w.writerow(keep); w.writerows([[x[k] for k in keep] for x in r])" \
      "$out/results.csv" "$out/results_no_wall.csv"
    files="results_no_wall.csv"
  else
    (cd "$dir" && RSPRIOR_JAX_CACHE=$cache python -m rsprior_jax train --env env1 --preset "${PRESET:-tiny}" --out "$out" \
      --overwrite --no-progress > "$out.log" 2>&1)
    files="eval.json metrics.csv episodes.csv"
  fi
  end=$(date +%s.%N)
  same=""
  if [ $i = 1 ]; then first=$out; else
    for f in $files; do cmp -s "$first/$f" "$out/$f" && same="$same $f=same" || same="$same $f=differs"; done
  fi
  echo "$i $v $(echo "$end - $start" | bc) s |$same | $(tail -n 1 "$out.log")"
done
