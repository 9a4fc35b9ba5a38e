#!/usr/bin/env bash
# One GPU: `bench --sections state_update` (the coalesce training alone, two trainings, no update parts) under each
# XLA_FLAGS variant, on ONE shared compile cache (so XLA's per-fusion autotuning choices, kept in the cache's folder,
# are shared and every variant runs the same kernels: equal parameter digests then mean the variant computes the
# same runs). VARIANTS: one line of XLA_FLAGS per variant (default: XLA's defaults, then while loops and conditionals
# added to the command buffers); ORDER: indices into VARIANTS (default "1 2 2 1"; each variant's first process
# compiles its chunk, the later ones read it from the cache). RUNS (default 48), EPISODES (default 160), REPEATS
# (trainings per process, default 2), LIMIT (seconds per process, default 200), SET_<i> (more NAME=VALUE config
# fields for variant i's trainings, e.g. SET_2="coalesce_wait_steps=150"; VARIANTS may then repeat a line), PROBE=0
# (no flag probe). First, each variant's flags are
# parsed by a small program (XLA aborts on an unknown flag), whose output is kept. Each process's JSON and stamped
# log are archived as $OUT/$TAG.tgz, after each process (so a call cut short keeps the processes that ended).
set -u
here=$(cd "$(dirname "$0")" && pwd)
[ -z "${RSPRIOR_JAX_CACHE:-}" ] && export RSPRIOR_JAX_CACHE=$(mktemp -d)
source "$here/gpu_start.sh"
gpu_start "${TAG:-flag_pairs}"
echo "cache $RSPRIOR_JAX_CACHE" | tee -a "$OUT/gpu.txt"
mapfile -t variants <<< "${VARIANTS:-$(printf '%s\n' '' '--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL')}"
probe='import jax, jax.numpy as jnp
w = jnp.eye(256) * 0.9
f = jax.jit(lambda x: jax.lax.fori_loop(0, 100, lambda i, c: jnp.tanh(c @ w) / (1 + jnp.abs(c).sum()), x))
print("probe ok", float(f(jnp.ones((256, 256))).sum()))'
i=0
for flags in "${variants[@]}"; do
  [ "${PROBE:-1}" = 0 ] && break
  i=$((i + 1)); dump=/tmp/probe_dump_$i; rm -rf "$dump"
  (export XLA_FLAGS="$flags --xla_dump_to=$dump --xla_dump_hlo_as_text --xla_dump_hlo_module_re=.*lambda.*"
   echo "variant $i: XLA_FLAGS=$flags"; timeout 60 python -c "$probe" 2>&1 | tail -n 3
   # where the command buffers are in the probe's optimised module (a while inside one: the loop is one graph)
   for f in "$dump"/*lambda*after_optimizations.txt; do cp "$f" "$OUT/probe_v${i}_$(basename "$f")"
     echo "  command_buffer computations: $(grep -c '^%command_buffer\|^command_buffer' "$f")"
     grep -n 'command_buffer\|while(' "$f" | cut -c1-160 | head -n 12; done) | tee -a "$OUT/probe.txt"
done
n=0
for i in ${ORDER:-1 2 2 1}; do
  n=$((n + 1)); tag="${n}_v${i}_${RUNS:-48}"; flags=${variants[$((i - 1))]:-}
  set_var="SET_$i"; sets=${!set_var:-}
  echo "$tag: XLA_FLAGS=$flags SET=$sets" | tee "$OUT/$tag.flags"
  (if [ -n "$flags" ]; then export XLA_FLAGS=$flags; else unset XLA_FLAGS; fi
   /usr/bin/time -f "$tag %e s wall" python "$here/stamp.py" timeout "${LIMIT:-200}" python -m rsprior_jax.bench \
     --sections state_update --repeats "${REPEATS:-2}" --episodes "${EPISODES:-160}" --modes coalesce --no-update-parts \
     --set "num_seeds=${RUNS:-48}" $sets --json "$OUT/$tag.json" > "$OUT/$tag.log" 2>&1 < /dev/null)
  tail -n 2 "$OUT/$tag.log"
  tar czf "$DEST/${TAG:-flag_pairs}.tgz" -C "$(dirname "$OUT")" "$(basename "$OUT")"  # kept if a later one is cut
done
