# Sourced by the GPU scripts: `gpu_start TAG` makes $OUT a fresh folder whose files are archived as $DEST/TAG.tgz
# on exit and wherever a script runs `eval "$ARCHIVE"` (the device returns few files per call; DEST is the caller's
# $OUT, default results/gpu), turns on the XLA cache and names the GPU.
gpu_start() {
  DEST=${OUT:-results/gpu}
  OUT=$(mktemp -d)/$1
  mkdir -p "$OUT" "$DEST"
  ARCHIVE="tar czf '$DEST/$1.tgz' --exclude='*/inflight' -C '$(dirname "$OUT")' '$1'"
  trap "$ARCHIVE" EXIT  # and `eval "$ARCHIVE"` between steps, so a call stopped at its limit keeps what was done
  export RSPRIOR_JAX_CACHE=${RSPRIOR_JAX_CACHE:-/tmp/rsprior_xla}
  nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
  python -c "import rliable" 2>/dev/null || echo "gpu_start: no rliable here, so closing summaries and the" \
    "study's choice step will fail (run files are kept); carry .whl_stats (experiments/device_stats_wheels.sh)" | tee -a "$OUT/gpu.txt" >&2
}
