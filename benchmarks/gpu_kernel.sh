#!/usr/bin/env bash
# The step kernel on the GPU in one device call: correctness against the XLA
# step (64 x 2 s), then per-step latency and throughput (64 and 4096 x 20 s).
# usage: bash benchmarks/gpu_kernel.sh OUTDIR
set -u
out=$1
source benchmarks/gpu_setup.sh
k() { echo "== $*" >&2; timeout ${KT:-280} python3 benchmarks/gpu_kernel.py "$@" 2>&1 \
      | grep '^{\|rror\|Triton' | tee -a "$out/gpu_kernel.jsonl"; }
k --batch 64 --duration 2 --check --repeats 2
k --batch 64 4096 --duration 20 --repeats 2 --xla
