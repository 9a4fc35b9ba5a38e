#!/usr/bin/env bash
# The reproduction on one GPU (default preset: 1200 episodes x 10 seeds per experiment), with
# JOBS experiments at a time (default 6, each its own process); extra arguments go to
# reproduce (e.g. --studies priors,baselines). The report and the run folders live in
# REPRO_DIR (default /tmp/rsprior_reproduce: outside the repository, so that a warm machine
# keeps them, checkpoints included, from one call to the next). A call is stopped with SIGINT
# after REPRODUCE_TIMEOUT s (default 480, under the 10-minute limit): the chunks and analyses
# in flight finish, interrupted runs checkpoint, and what finished is recorded in
# summary.json. REPRO_DIR without checkpoints is then archived as $OUT/reproduce.tgz.
# On a fresh machine, an archive of an earlier call placed at results/reproduce_carry.tgz
# (untracked, so it travels with the working tree) is unpacked first: finished runs are
# skipped and recorded analyses kept; a run that was stopped restarts.
set -u
OUT=${OUT:-.}
REPRO_DIR=${REPRO_DIR:-/tmp/rsprior_reproduce}
mkdir -p "$OUT"
if [ ! -d "$REPRO_DIR/runs" ] && [ -f results/reproduce_carry.tgz ]; then
  mkdir -p "$REPRO_DIR" && tar xzf results/reproduce_carry.tgz -C "$REPRO_DIR" && echo "unpacked results/reproduce_carry.tgz"
fi
mkdir -p "$REPRO_DIR/runs"
export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2}  # several processes share the host's cores (t-SNE, PCA)
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
timeout -s INT "${REPRODUCE_TIMEOUT:-480}" python -m rsprior_jax.reproduce --out "$REPRO_DIR/reports" \
  --runs-dir "$REPRO_DIR/runs" --jobs "${JOBS:-6}" --no-progress --drop-checkpoints "$@" \
  > "$REPRO_DIR/log.txt" 2> "$REPRO_DIR/err.txt"
rc=$?
grep -v "^\[" "$REPRO_DIR/log.txt" | tail -n 25; echo "$(wc -l < "$REPRO_DIR/log.txt") lines in the whole log"; tail -n 8 "$REPRO_DIR/err.txt"
cp "$REPRO_DIR/log.txt" "$REPRO_DIR/reports/log.txt" 2>/dev/null
tar czf "$OUT/reproduce.tgz" -C "$REPRO_DIR" --exclude='*/checkpoints' reports runs
du -sh "$OUT/reproduce.tgz"
exit $rc
