#!/usr/bin/env bash
# Two trees of the project against each other on the GPU, in one device call: the
# per-step latency at population 64 and 4096 walkers x 20 s for both, the new
# tree's curve (1024 and 16384 walkers x 20 s), the new tree with
# small_sums=elementwise at population 64, and the kernels of one step of both
# (benchmarks/kernels.py). The most wanted numbers come first.
# usage: bash benchmarks/gpu_ab.sh OUTDIR BASEDIR [NEWDIR]
#   BASEDIR, NEWDIR: exported trees (reflex_mjx/, assets/, benchmarks/), e.g.
#   git archive <commit> reflex_mjx assets benchmarks | tar x -C .base  (carry them)
#   NEWDIR defaults to this checkout.
set -u
out=$1
base=$(cd "$2" && pwd)
new=$(cd "${3:-.}" && pwd)
source benchmarks/gpu_setup.sh
k() { local dir=$1 v=$2; shift 2
      (cd "$dir" && PYTHONPATH=/tmp/site:$dir python3 "$new/benchmarks/kernels.py" --batch 64 \
       --pipelines fused "$@") 2>&1 | grep '^{\|rror' | sed "s/^{/{\"version\": \"$v\", /" \
       >> "$out/kernels.jsonl"; }
b() { local dir=$1 v=$2; shift 2; echo "== $v $*" >&2
      (cd "$dir" && PYTHONPATH=/tmp/site:$dir python3 -m reflex_mjx.cli bench --device gpu "$@") \
      2>&1 | grep '^{\|rror' | sed "s/^{/{\"version\": \"$v\", /" | tee -a "$out/gpu_ab.jsonl"; }
b "$new" new --batch 64 --duration 2 --repeats 3
b "$base" base --batch 64 --duration 2 --repeats 3
b "$new" new --batch 4096 --duration 20 --repeats 2
b "$base" base --batch 4096 --duration 20 --repeats 2
b "$new" new --batch 1024 16384 --duration 20 --repeats 1
b "$new" new-elementwise --batch 64 --duration 2 --repeats 3 --set small_sums=elementwise
k "$new" new; k "$base" base
cut -c1-240 "$out/kernels.jsonl"
