#!/usr/bin/env bash
# The default (fused) step on the GPU, one device call: throughput vs population
# (20 s simulated), the lean pipeline as the same-run baseline, and the per-step
# latency at population 64.
# usage: bash benchmarks/gpu_final.sh OUTDIR      (writes OUTDIR/gpu_final.jsonl)
set -u
out=$1
source benchmarks/gpu_setup.sh
run() { echo "== $*" >&2; python3 -m reflex_mjx.cli bench --device gpu "$@" 2>&1 \
        | grep '^{\|rror' | tee -a "$out/gpu_final.jsonl"; }
run --batch 1024 4096 16384 --duration 20 --repeats 2
run --batch 4096 --duration 20 --repeats 2 --set pipeline=lean
run --batch 64 --duration 2 --repeats 3 --set pipeline=lean
run --batch 64 --duration 2 --repeats 3

