#!/usr/bin/env bash
# gpu_kernel.sh for a short device call: the kernel's compile time and a short
# run first, then its 20 s timings (walker 0 is the shipped gait, whose summary
# checks the result), then the check against the XLA step. A session of
# 2026-12-15 got one H200 call of 190 s and no line back: the kernel's compile
# or its 64 + 4096 x 20 s runs took longer; the first line here tells which. usage: bash benchmarks/gpu_kernel_short.sh OUTDIR SECONDS
set -u
out=$1
budget=${2:-240}
source benchmarks/gpu_setup.sh
t0=$(date +%s)
left() { echo $(( budget - ($(date +%s) - t0) )); }
k() { local lim; lim=$(left); [ "$lim" -lt 30 ] && { echo "skipped: $*" >&2; return; }
      echo "== $* (t=$(( $(date +%s) - t0 )) s)" >&2
      timeout "$lim" python3 benchmarks/gpu_kernel.py "$@" 2>&1 \
      | grep '^{\|rror\|riton' | tee -a "$out/gpu_kernel.jsonl"; }
k --batch 64 --duration 0.5 --steps-per-call 500 --repeats 2
k --batch 64 4096 --duration 20 --repeats 2
k --batch 64 --duration 2 --check --repeats 1
echo "done t=$(( $(date +%s) - t0 )) s" >&2
