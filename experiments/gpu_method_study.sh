#!/usr/bin/env bash
# The reliability study of the reward-shaped priors on env1 (results/method_study/PLAN.md), on one GPU.
#   STUDY_SEED=1000 SEEDS=8 (selection seeds)   bash experiments/gpu_method_study.sh select
#   STUDY_SEED=2000 SEEDS=10 (report seeds)     bash experiments/gpu_method_study.sh report 'NAME k=v ...' [--set ...]
# "select" trains every arm of the plan: the dynamic arms (hyperparameter points of the default
# static config) as one sweep, and each static arm as its own sweep, all as processes sharing the
# GPU at once. "report" trains the chosen arm, the current default and the autoencoder on the
# report seeds. Sweep folders are archived as $OUT/<mode>.tgz (runs/*.json, results.csv, summary.md).
set -u
MODE=${1:?select or report}
shift
source "$(dirname "$0")/gpu_start.sh"
gpu_start "$MODE"
export XLA_PYTHON_CLIENT_PREALLOCATE=false OMP_NUM_THREADS=2
S=${STUDY_SEED:-1000}; N=${SEEDS:-8}; T=${STUDY_TIMEOUT:-540}
sweep() {  # sweep NAME [sweep args...]: one sweep folder $OUT/NAME, its log beside it
  local name=$1; shift
  /usr/bin/time -f "$name %e s wall" timeout -s INT "$T" python -m rsprior_jax.sweep --env env1 --seeds "$N" --seed "$S" \
    --out "$OUT/$name" --no-progress --overwrite "$@" > "$OUT/$name.log" 2>&1
  echo "$name exit $?: $(tail -n 2 "$OUT/$name.log" | tr '\n' ' ')"
  rm -rf "$OUT/$name/inflight"
}
MEM=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -n 1)
if [ "$MODE" = select ]; then
  # all 9 x N dynamic runs in one program where the card holds them (~0.9 GB a run), else two chunks
  if [ "${MEM:-0}" -gt 100000 ]; then DYN_CHUNK=$((9 * N)); else DYN_CHUNK=$((9 * N / 2)); fi
  sweep dynamic --chunk-size "$DYN_CHUNK" \
    --point default \
    --point quantile_10_30 dynamics_pair_frac=0.1 causality_pair_frac=0.3 \
    --point quantile_25_50 dynamics_pair_frac=0.25 causality_pair_frac=0.5 \
    --point no_dynamics_priors w_proportionality=0 w_repeatability=0 \
    --point two_updates max_state_updates=2 \
    --point aligned align_states=1 \
    --point branch_priors w_branch=1 \
    --point reg_sum w_reg_sum=0.001 \
    --point combined dynamics_pair_frac=0.1 causality_pair_frac=0.3 align_states=1 w_branch=1 &
  sweep beams40 --chunk-size "$N" --point default --env-set n_beams=40 &
  sweep camera_only --chunk-size "$N" --point default --set modality=camera &
  sweep lidar_only --chunk-size "$N" --point default --set modality=lidar &
  sweep rmsnorm_fusion --chunk-size "$N" --point default --set fusion=rmsnorm &
  sweep paper --chunk-size "$N" --preset paper --point default &
  wait
else
  CHOSEN=${1:?the chosen point, e.g. 'aligned align_states=1'}; shift
  sweep chosen --chunk-size "$N" --point $CHOSEN "$@" &
  sweep current_default --chunk-size "$N" --point default &
  sweep autoencoder --chunk-size "$N" --point default --set representation=autoencoder &
  wait
fi
nvidia-smi --query-gpu=memory.used --format=csv,noheader
