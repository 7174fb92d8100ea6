#!/usr/bin/env bash
# One GPU node, several searches side by side, started detached (setsid) so that they run
# on across device calls while the machine stays held:
#   GPU   the human preset from the nominal table (seed 2) with the CUDA step kernel: CMA-ES
#         end to end on the GPU; then nothing else shares the GPU until it ends
#   GPU   a robust refinement of the shipped gait: 8 perturbed starts x 2 time steps per
#         individual (1,024 walkers a generation, the CUDA kernel), cost = worst rollout
#         (skipped with GPU_ROBUST=0, so that the search's time is the GPU's alone)
#   CPU   2-core searches (the C step kernel) from CONFIGS on the remaining cores
# usage: bash experiments/human_gait/device_run.sh WORK CONFIGS WALL_S
#        bash experiments/human_gait/device_run.sh --collect WORK OUT   (tar of the results)
set -u
if [ "$1" = "--collect" ]; then
  work=$2; out=$3
  tar czf "$out/results.tgz" --exclude='checkpoint.*' -C "$(dirname "$work")" "$(basename "$work")"
  for f in "$work"/*.log; do echo "== $f"; grep -v "import warp\|import mujoco_warp" "$f" | tail -2; done
  exit 0
fi
work=$1; configs=$2; wall=$3
mkdir -p "$work"
source benchmarks/recipes/gpu_setup.sh
export PYTHONUNBUFFERED=1 REFLEX_MJX_CACHE=$PWD/.cache
fw=experiments/find_walking/find_walking.py
# GPU search from the nominal table (the same search as the CPU's seed 2), timed
setsid bash -c "( time taskset -c 0,1 python3 $fw --out $work/gpu_s2 --preset human --seed 2 \
    --step-kernel cuda --max-wall-s $wall ) > $work/gpu_s2.log 2>&1" < /dev/null &
# GPU robust refinement of the shipped gait (GPU_ROBUST=0 leaves the GPU to the search)
[ "${GPU_ROBUST:-1}" = 1 ] && setsid bash -c "taskset -c 2,3 python3 $fw --out $work/gpu_robust --start assets/params/walk_1p3.toml \
    --preset human --set cost.shaping_branches=walking --set cost.w_grf=300 --set cost.w_stop=1 \
    --robust 8 --check-dt 0.00025 --popsize 64 --sigma 0.02 --stages 20:1000 --seed 41 \
    --step-kernel cuda --max-wall-s $wall > $work/gpu_robust.log 2>&1" < /dev/null &
# CPU searches, 2 cores each, from core 4 on
export JAX_PLATFORMS=cpu
slot=2
while read -r name seed flags; do
  case "$name" in ''|'#'*) continue;; esac
  c0=$((2 * slot)); c1=$((2 * slot + 1))
  if [ "$c1" -ge "$(nproc)" ]; then echo "no cores left for $name" >&2; break; fi
  setsid bash -c "taskset -c $c0,$c1 python3 $fw --out $work/$name --seed $seed \
      --max-wall-s $wall $flags > $work/$name.log 2>&1" < /dev/null &
  slot=$((slot + 1))
done < "$configs"
sleep 5; ps aux | grep -c "[f]ind_walking"
