#!/usr/bin/env bash
# `train` of PRESET (default tiny) on env1, timed from the shell, each run with an empty compile cache of its own, in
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
  (cd "$dir" && RSPRIOR_JAX_CACHE=$cache python -m rsprior_jax train --env env1 --preset "${PRESET:-tiny}" --out "$out" \
    --overwrite --no-progress > "$out.log" 2>&1)
  end=$(date +%s.%N)
  same=""
  if [ $i = 1 ]; then first=$out; else
    for f in eval.json metrics.csv episodes.csv; do cmp -s "$first/$f" "$out/$f" && same="$same $f=same" || same="$same $f=differs"; done
  fi
  echo "$i $v $(echo "$end - $start" | bc) s |$same | $(tail -n 1 "$out.log")"
done
