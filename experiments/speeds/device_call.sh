#!/usr/bin/env bash
# One device call (at most 10 min): the 64 x 64 robustness map timed on the GPU (CUDA
# kernel), then experiments/human_gait/device_run.sh (the nominal search end to end on the
# CUDA kernel, a GPU robust refinement, and 2-core CPU searches from CONFIGS), stopped after
# WALL_S, and their results packed into $OUT.
# usage: bash experiments/speeds/device_call.sh CONFIGS WALL_S
set -u
configs=$1; wall=$2
work=/tmp/dev_work; mkdir -p "$work" "$OUT"
source benchmarks/recipes/gpu_setup.sh
export PYTHONUNBUFFERED=1 REFLEX_MJX_CACHE=$PWD/.cache
mags=$(python3 -c "print(' '.join(f'{400*i/63:.2f}' for i in range(64)))")
phs=$(python3 -c "print(' '.join(f'{100*i/64:.2f}' for i in range(64)))")
( time timeout 200 python3 -m reflex_mjx.cli perturb --params assets/params/walk_1p3.toml \
    --push-direction forward --magnitudes $mags --phases $phs --offsets 1 --duration 10 \
    --step-kernel cuda --out "$OUT/grid64_gpu" ) > "$OUT/grid64_gpu.log" 2>&1
tail -3 "$OUT/grid64_gpu.log"; grep -h wall_s "$OUT/grid64_gpu/robustness.json" | head -1
rm -f "$OUT/grid64_gpu/robustness.csv"
t_left=$(( wall - SECONDS ))
echo "searches for $t_left s"
bash experiments/human_gait/device_run.sh "$work" "$configs" "$t_left"
sleep $(( t_left + 15 ))
pkill -INT -f find_walking.py; sleep 20
bash experiments/human_gait/device_run.sh --collect "$work" "$OUT"
ls -la "$OUT"
