#!/usr/bin/env bash
# GPU search for walking on the lent device (see benchmarks/README.md for setup).
# usage: bash experiments/device_walk.sh OUTDIR POPSIZE STAGES WALL_S [START]
set -eu
out=$1; pop=$2; stages=$3; wall=$4; start=${5:-}
python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
mkdir -p "$out"
if [ -d results_in ]; then cp -r results_in/. "$out"/; fi
python3 -u experiments/find_walking.py --out "$out" --popsize "$pop" --stages "$stages" \
  --max-wall-s "$wall" ${start:+--start "$start"} 2>&1 | grep -v "import warp\|import mujoco_warp"
