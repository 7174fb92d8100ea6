#!/usr/bin/env bash
# The step kernel on the GPU in one device call: correctness against the XLA
# step (64 x 2 s), per-step latency and throughput of the kernel (64 and 4096 x
# 20 s), then the XLA step at the same sizes and a second kernel shape while
# time is left (each line is appended to OUTDIR/gpu_kernel.jsonl as measured).
# usage: bash benchmarks/gpu_kernel.sh OUTDIR [seconds available, default 520]
set -u
out=$1
budget=${2:-520}
source benchmarks/gpu_setup.sh
t0=$(date +%s)
left() { echo $(( budget - ($(date +%s) - t0) )); }
k() { local lim=$1; shift; [ "$lim" -gt "$(left)" ] && lim=$(left)
      [ "$lim" -lt 30 ] && { echo "skipped (no time): $*" >&2; return; }
      echo "== $* (t=$(( $(date +%s) - t0 )) s, limit $lim s)" >&2
      timeout "$lim" python3 benchmarks/gpu_kernel.py "$@" 2>&1 \
      | grep '^{\|rror\|riton' | tee -a "$out/gpu_kernel.jsonl"; }
k 200 --batch 64 --duration 0.5 --steps-per-call 500 --repeats 2
k 240 --batch 64 --duration 2 --check --repeats 2
k 150 --batch 64 4096 --duration 20 --repeats 2
k 120 --batch 64 --duration 20 --repeats 2 --xla-only
k 100 --batch 4096 --duration 20 --repeats 2 --xla-only
k 100 --batch 64 --duration 20 --repeats 2 --block 64 --warps 2 --steps-per-call 40000
echo "done t=$(( $(date +%s) - t0 )) s" >&2
