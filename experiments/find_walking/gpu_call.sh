#!/usr/bin/env bash
# One device call (at most 10 min): CMA-ES searches end to end on one GPU, several seeds of
# the one command (`find_walking.py --preset human`) sharing the GPU (CUDA step kernel, 2
# host cores each), plus 2-core CPU searches (C kernel) from CONFIGS on the cores left. Every
# search is stopped (checkpointed) after WALL_S; run directories, checkpoints included, and
# (with PACK_CACHE=1) the compile cache are packed into $OUT, so that a later call resumes
# them: unpack the returned runs.tgz into .gpu_runs/ (cache.tgz into .cache/) and carry it.
# CONFIGS lines: `NAME SEED FLAGS` (a find_walking.py search), or `!NAME COMMAND` (any
# command, e.g. a check of a gait, run on the next 2 cores; output in NAME.log); a NAME that
# starts with @ runs its search on the GPU (CUDA step kernel) instead of the C kernel, and
# `!@NAME COMMAND` runs the command with the GPU visible (JAX_PLATFORMS unset).
# usage: bash experiments/find_walking/gpu_call.sh "SEEDS" CONFIGS WALL_S
set -u
seeds=$1; configs=$2; wall=$3
work=$PWD/.gpu_runs; mkdir -p "$work" "$OUT"
source benchmarks/recipes/gpu_setup.sh
export PYTHONUNBUFFERED=1 REFLEX_MJX_CACHE=$PWD/.cache
fw=experiments/find_walking/find_walking.py
slot=0
for seed in $seeds; do
  c0=$((2 * slot)); c1=$((2 * slot + 1))
  setsid bash -c "( time taskset -c $c0,$c1 python3 $fw --out $work/gpu_s$seed --preset human \
      --seed $seed --step-kernel cuda --max-wall-s $wall ) >> $work/gpu_s$seed.log 2>&1" < /dev/null &
  slot=$((slot + 1))
done
while read -r name seed flags; do
  case "$name" in ''|'#'*) continue;; esac
  c0=$((2 * slot)); c1=$((2 * slot + 1))
  if [ "$c1" -ge "$(nproc)" ]; then echo "no cores left for $name" >&2; break; fi
  if [ "${name:0:1}" = "!" ]; then
    env=JAX_PLATFORMS=cpu; name=${name:1}
    if [ "${name:0:1}" = "@" ]; then name=${name:1}; env=""; fi
    setsid bash -c "$env taskset -c $c0,$c1 timeout -s INT $wall $seed $flags >> $work/$name.log 2>&1" < /dev/null &
    slot=$((slot + 1)); continue
  fi
  env=JAX_PLATFORMS=cpu
  if [ "${name:0:1}" = "@" ]; then name=${name:1}; env=""; flags="$flags --step-kernel cuda"; fi
  setsid bash -c "$env taskset -c $c0,$c1 python3 $fw --out $work/$name --seed $seed \
      --max-wall-s $wall $flags >> $work/$name.log 2>&1" < /dev/null &
  slot=$((slot + 1))
done < "$configs"
sleep 5; echo "$(pgrep -c -f "^python3 [^ ]*find_walking") searches running"
# find_walking stops itself after WALL_S (a checkpoint at the generation it reached)
while pgrep -f "find_walking.py|nudge.py|taskset -c" > /dev/null && [ "$SECONDS" -lt $((wall + 40)) ]; do sleep 5; done
pkill -INT -f find_walking.py; sleep 10
for f in "$work"/*.log; do echo "== $f"; grep -v "import warp\|import mujoco_warp" "$f" | tail -3; done
tar czf "$OUT/runs.tgz" -C "$work" .
[ "${PACK_CACHE:-0}" = 1 ] && tar czf "$OUT/cache.tgz" -C "$PWD/.cache" . 2>/dev/null
ls -la "$OUT"
