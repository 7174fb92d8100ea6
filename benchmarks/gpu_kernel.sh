#!/usr/bin/env bash
# The step kernel on the GPU in one device call: correctness against the XLA
# step (64 x 2 s), per-step latency and throughput against the XLA step
# (64 and 4096 x 20 s), then other kernel shapes while time is left.
# usage: bash benchmarks/gpu_kernel.sh OUTDIR
set -u
out=$1
source benchmarks/gpu_setup.sh
t0=$(date +%s)
k() { local lim=$1; shift; echo "== $* (t=$(( $(date +%s) - t0 )) s)" >&2
      timeout "$lim" python3 benchmarks/gpu_kernel.py "$@" 2>&1 \
      | grep '^{\|rror\|Triton\|riton' | tee -a "$out/gpu_kernel.jsonl"; }
k 300 --batch 64 --duration 2 --check --repeats 2
k 240 --batch 64 4096 --duration 20 --repeats 2 --xla
left=$(( 540 - ($(date +%s) - t0) ))
[ "$left" -gt 60 ] && k "$left" --batch 64 --duration 20 --repeats 2 --block 64 --warps 2 \
  --steps-per-call 40000
echo "done t=$(( $(date +%s) - t0 )) s" >&2
