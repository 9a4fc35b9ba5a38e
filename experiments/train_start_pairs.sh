#!/usr/bin/env bash
# `train` (env1) from two copies of the package, warm, on one compile cache, each output line stamped
# (experiments/stamp.py) and each process timed by /usr/bin/time. BEFORE, AFTER: folders holding a copy of the package
# (rsprior_jax/, assets/; `git archive COMMIT rsprior_jax assets | tar x -C DIR`); each runs once uncounted first (it
# fills the cache and keeps its programs), then ORDER (default "b a a b b a a b"; b: BEFORE, a: AFTER). PRESET (default
# tiny), EPISODES (default 40), SEEDS (default: the preset's), LIMIT (each process's time limit, default 300 s).
# OUT: where the logs, eval.json files and timeline.json (experiments/train_timeline.py) go. On the GPU host, source
# gpu_start.sh first for the card's line (gpu.txt).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
: "${BEFORE:?}" "${AFTER:?}" "${OUT:?}"
mkdir -p "$OUT"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-$(mktemp -d)} PYTHONUNBUFFERED=1
run() {  # label folder
  (cd "$2" && PYTHONPATH="$2:${PYTHONPATH:-}" /usr/bin/time -f "wall %e s" python "$here/stamp.py" \
     timeout "${LIMIT:-300}" python -m rsprior_jax train --env env1 --preset "${PRESET:-tiny}" \
     --episodes "${EPISODES:-40}" ${SEEDS:+--seeds "$SEEDS"} --out "/tmp/start_pairs_$1" --overwrite \
     > "$OUT/$1.log" 2>&1) || true
  cp "/tmp/start_pairs_$1/eval.json" "$OUT/$1.eval.json" 2>/dev/null || true
  tail -n 1 "$OUT/$1.log"
}
run fill_b "$BEFORE"; run fill_a "$AFTER"
i=0
for x in ${ORDER:-b a a b b a a b}; do
  i=$((i + 1))
  if [ "$x" = b ]; then run "${i}_before" "$BEFORE"; else run "${i}_after" "$AFTER"; fi
done
python "$here/train_timeline.py" "$OUT"/*.log > "$OUT/timeline.json"
