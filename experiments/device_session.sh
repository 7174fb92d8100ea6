#!/usr/bin/env bash
# One device call: GPU benchmark, then the GPU walking search for the rest of the budget.
# usage: bash experiments/device_session.sh OUTDIR WALK_WALL_S POPSIZE STAGES
set -u
out=$1; wall=$2; pop=$3; stages=$4
python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
python3 -m reflex_mjx.cli bench --device gpu --batch 1 64 1024 4096 --duration 20 --repeats 2 \
  2>&1 | grep -v "import warp\|import mujoco_warp" > "$out/bench_gpu.jsonl"
cat "$out/bench_gpu.jsonl"
mkdir -p /tmp/walk
python3 -u experiments/find_walking.py --out /tmp/walk --popsize "$pop" --stages "$stages" \
  --max-wall-s "$wall" 2>&1 | grep -v "import warp\|import mujoco_warp" > "$out/walk_gpu.log"
tail -3 "$out/walk_gpu.log"
(cd /tmp && tar czf "$out/walk_gpu.tgz" walk)
