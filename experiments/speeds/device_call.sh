#!/usr/bin/env bash
# One device call (at most 10 min): the 64 x 64 robustness map timed on the GPU (CUDA
# kernel), then experiments/find_walking/gpu_call.sh for the time left: the nominal search
# end to end on the CUDA kernel (seed 2), a GPU robust refinement of the shipped gait, and
# 2-core CPU searches from CONFIGS; run directories packed into $OUT/runs.tgz.
# usage: bash experiments/speeds/device_call.sh CONFIGS WALL_S
set -u
configs=$1; wall=$2
mkdir -p "$OUT"
source benchmarks/recipes/gpu_setup.sh
export PYTHONUNBUFFERED=1 REFLEX_MJX_CACHE=$PWD/.cache
mags=$(python3 -c "print(' '.join(f'{400*i/63:.2f}' for i in range(64)))")
phs=$(python3 -c "print(' '.join(f'{100*i/64:.2f}' for i in range(64)))")
( time timeout 200 python3 -m reflex_mjx.cli perturb --params assets/params/walk_1p3.toml \
    --push-direction forward --magnitudes $mags --phases $phs --offsets 1 --duration 10 \
    --step-kernel cuda --out "$OUT/grid64_gpu" ) > "$OUT/grid64_gpu.log" 2>&1
tail -3 "$OUT/grid64_gpu.log"; grep -h wall_s "$OUT/grid64_gpu/robustness.json" | head -1
rm -f "$OUT/grid64_gpu/robustness.csv"
t_left=$(( wall - SECONDS - 60 ))
echo "searches for $t_left s"
# the GPU robust refinement (8 perturbed starts x 2 time steps an individual), then CONFIGS
all=$(mktemp)
echo "@gpu_robust 41 --start assets/params/walk_1p3.toml --preset human --set cost.shaping_branches=walking --set cost.w_grf=300 --set cost.w_stop=1 --robust 8 --check-dt 0.00025 --popsize 64 --sigma 0.02 --stages 20:1000" > "$all"
cat "$configs" >> "$all"
bash experiments/find_walking/gpu_call.sh "2" "$all" "$t_left"
