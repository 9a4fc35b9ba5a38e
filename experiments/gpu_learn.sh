#!/usr/bin/env bash
# env1 learning result on one GPU: reward-shaped priors (3 seeds) and the true-pose baseline.
# Extra arguments go to every run (e.g. --hyper gamma=0.95).
set -u
OUT=${OUT:-runs/gpu}
python -m rsprior_jax train --env env1 --seeds 3 --out "$OUT/env1_priors" --overwrite --no-progress "$@"
python -m rsprior_jax train --env env1 --seeds 3 --out "$OUT/env1_true_pose" --overwrite --no-progress --set representation=true_pose "$@"
