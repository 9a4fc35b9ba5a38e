#!/usr/bin/env bash
# The reliability study of the reward-shaped priors on env1 (results/method_study/PLAN.md), in one
# GPU call:   bash experiments/gpu_method_study.sh
# 1. Selection seeds (base 1000, SEL seeds): every arm of the plan, the dynamic arms (hyperparameter
#    points of the default static config) as one sweep, each static arm as its own sweep; at the
#    same time, on the report seeds (base 2000, REP seeds), the current default and the autoencoder.
# 2. The plan's choice rule picks an arm from the selection seeds alone
#    (method_study_report.py --choose); that arm is then trained on the report seeds.
# All sweeps are processes sharing the GPU. Sweep folders are archived as $OUT/study.tgz.
# REUSE=DIR: a sweep whose folder in DIR (an earlier call's unpacked study/) holds results.csv is copied
# and resumed (its finished runs kept; other arguments refused); the others run as above, then the
# choice and the chosen arm.
# The choice step needs rliable on the machine (experiments/device_stats_wheels.sh).
# DRY_RUN=1: every sweep at the tiny preset, 12 episodes, a State-Net update every 4 (the `paper` arm
# becomes tiny too): the script's whole flow in minutes on a CPU, e.g.
#   DRY_RUN=1 SEL=2 REP=2 STUDY_TIMEOUT=900 CALL_BUDGET=1500 OUT=/tmp/dry bash experiments/gpu_method_study.sh
set -u
source "$(dirname "$0")/gpu_start.sh"
gpu_start study
trap 'exit 143' TERM  # a stop still archives what finished (gpu_start's EXIT trap)
export XLA_PYTHON_CLIENT_PREALLOCATE=false OMP_NUM_THREADS=2
SEL=${SEL:-8}; REP=${REP:-10}; T=${STUDY_TIMEOUT:-380}
HERE=$(dirname "$0")
DRY_SET=(random_episodes=4 state_update_every=4)
sweep() {  # sweep NAME BASE_SEED SEEDS [sweep args...]: one sweep folder $OUT/NAME, its log beside it
  local name=$1 base=$2 n=$3; shift 3
  local fresh=--overwrite
  if [ -n "${REUSE:-}" ] && [ -f "$REUSE/$name/results.csv" ]; then
    # Finished in an earlier call: copied and resumed, so its finished runs are kept, the rest (if any)
    # train, and a sweep of other arguments is refused.
    cp -r "$REUSE/$name" "$OUT/$name" || { echo "$name: cannot copy $REUSE/$name" >&2; return 1; }
    [ -f "$REUSE/$name.log" ] && cp "$REUSE/$name.log" "$OUT/$name.earlier.log"
    fresh=""; echo "$name: resuming the copy of $REUSE/$name"
  fi
  local extra=("$@")
  if [ "${DRY_RUN:-0}" = 1 ]; then  # --set takes one list: the dry run's fields join the arm's
    extra=(); local had=0
    for a in "$@"; do extra+=("$a"); [ "$a" = --set ] && { extra+=("${DRY_SET[@]}"); had=1; }; done
    [ "$had" = 1 ] || extra+=(--set "${DRY_SET[@]}")
    extra+=(--preset tiny --episodes 12)
  fi
  /usr/bin/time -f "$name %e s wall" timeout -s INT "$T" python -m rsprior_jax.sweep --env env1 --seeds "$n" \
    --seed "$base" --out "$OUT/$name" --no-progress $fresh "${extra[@]}" > "$OUT/$name.log" 2>&1
  echo "$name exit $?: $(tail -n 2 "$OUT/$name.log" | tr '\n' ' ')"
  rm -rf "$OUT/$name/inflight"
}
# The study compared variants of the State-Net's plain concatenation (fusion=concat, the default until
# 2026-12-21, when this study made rmsnorm the default): every arm but rmsnorm_fusion sets it, so the
# study reruns as it ran.
declare -A STATIC=([dynamic]="--set fusion=concat" [beams40]="--env-set n_beams=40 --set fusion=concat"
                   [camera_only]="--set modality=camera fusion=concat"
                   [rmsnorm_fusion]="--set fusion=rmsnorm" [paper]="--preset paper")
POINTS=("default" "quantile_10_30 dynamics_pair_frac=0.1 causality_pair_frac=0.3"
        "no_dynamics_priors w_proportionality=0 w_repeatability=0" "two_updates max_state_updates=2"
        "aligned align_states=1" "branch_priors w_branch=1"
        "combined dynamics_pair_frac=0.1 causality_pair_frac=0.3 align_states=1 w_branch=1")
if [ -n "${POINTS_ONLY:-}" ]; then  # POINTS_ONLY="NAME ...": only these dynamic arms (a short call)
  kept=(); for p in "${POINTS[@]}"; do [[ " $POINTS_ONLY " == *" ${p%% *} "* ]] && kept+=("$p"); done; POINTS=("${kept[@]}")
fi
args=(); for p in "${POINTS[@]}"; do args+=(--point $p); done
pids=()
sweep select_dynamic 1000 "$SEL" --chunk-size "${DYN_CHUNK:-$(( ${#POINTS[@]} * SEL ))}" ${STATIC[dynamic]} "${args[@]}" & pids+=($!)
# ONLY_DYNAMIC=1: the dynamic arms on the selection seeds alone (a short call)
[ "${ONLY_DYNAMIC:-0}" = 1 ] && { wait "${pids[@]}"; exit 0; }
for s in beams40 camera_only rmsnorm_fusion paper; do
  sweep "select_$s" 1000 "$SEL" --chunk-size "$SEL" ${STATIC[$s]} --point default & pids+=($!)
done
# SELECT_ONLY=1: every arm on the selection seeds, no report seeds and no choice (a short call)
[ "${SELECT_ONLY:-0}" = 1 ] && { wait "${pids[@]}"; exit 0; }
sweep report_current_default 2000 "$REP" --chunk-size "$REP" ${STATIC[dynamic]} --point default &
MEM=$(nvidia-smi --query-gpu=memory.total --format=csv,noheader,nounits | head -n 1)
autoencoder() { sweep report_autoencoder 2000 "$REP" --chunk-size "$REP" --set representation=autoencoder fusion=concat --point default; }
if [ "${MEM:-0}" -gt 100000 ]; then autoencoder & fi  # ~0.65 GB a run: on a smaller card it waits for the selection
wait "${pids[@]}"
if [ "${MEM:-0}" -le 100000 ]; then autoencoder & fi
expect=select_dynamic; for s in beams40 camera_only rmsnorm_fusion paper; do expect+=",select_$s"; done
choice=$(python "$HERE/method_study_report.py" choose "$OUT"/select_* --baseline select_dynamic --choose --expect "$expect")
echo "chosen on the selection seeds: $choice"
folder=${choice%%|*}; rest=${choice#*|}; point=${rest%%|*}; kv=${rest#*|}
T=$(( ${CALL_BUDGET:-560} - SECONDS )); [ "$T" -lt 60 ] && T=60  # what is left of the call
if [ -n "$folder" ] && [ "$folder/$point" != "dynamic/default" ]; then
  sweep report_chosen 2000 "$REP" --chunk-size "$REP" ${STATIC[$folder]} --point "$point" $kv &
fi
wait
nvidia-smi --query-gpu=memory.used --format=csv,noheader
