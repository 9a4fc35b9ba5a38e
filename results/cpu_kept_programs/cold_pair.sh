# cold default-preset train (10 seeds, 16 episodes): before (d2e copy) / kept (this checkout), each an empty cache
set -u
out=/work/main/results/cpu_kept_programs
for T in 1_before 2_kept 3_kept 4_before; do
  case $T in *before) P=/work/main/build/pk/d2e;; *) P=/work/main;; esac
  (cd $P && export RSPRIOR_JAX_CACHE=$(mktemp -d) JAX_LOG_COMPILES=1 PYTHONUNBUFFERED=1 PYTHONPATH=$P && \
   /usr/bin/time -f "wall %e s" python /work/main/experiments/stamp.py timeout 600 python -m rsprior_jax train --env env1 \
     --preset default --seeds 10 --episodes 16 --out /tmp/cold_$T --overwrite > /tmp/cold_$T.log 2>&1)
  tail -1 /tmp/cold_$T.log
done
