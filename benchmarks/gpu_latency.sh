#!/usr/bin/env bash
# GPU per-step latency levers at population 64: scan unroll and XLA command buffers.
set -u
out=$1
python3 -m pip install -q --no-index --no-deps --target /tmp/site .whl/*.whl 2>/dev/null
export PYTHONPATH=/tmp/site:$PWD
b() { python3 -m reflex_mjx.cli bench --device gpu --batch 64 --duration 2 --repeats 3 "$@" \
      2>&1 | grep '^{' ; }
for u in 8 1; do echo "{\"lever\": \"unroll=$u\"}"; b --unroll $u; done >> "$out/gpu_latency.jsonl"
XLA_FLAGS="--xla_gpu_enable_command_buffer=" b --unroll 1 | sed 's/^/{"lever":"no command buffers"}\n/' >> "$out/gpu_latency.jsonl"
cat "$out/gpu_latency.jsonl"
