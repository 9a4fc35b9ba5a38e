# one cold default-preset train (10 seeds, 16 episodes) from folder $1, stamped, JAX compile log on
set -u
cd "$1"
export RSPRIOR_JAX_CACHE=$(mktemp -d) JAX_LOG_COMPILES=1 PYTHONUNBUFFERED=1 PYTHONPATH="$1"
/usr/bin/time -f "wall %e s" python /work/main/experiments/stamp.py timeout 850 python -m rsprior_jax train --env env1 \
  --preset default --seeds 10 --episodes 16 --out /tmp/ab_out_$2 --overwrite > "$3" 2>&1
