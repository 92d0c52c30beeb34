#!/usr/bin/env bash
# The GPU runs of one session, in one call (device time is counted while a machine is held), by priority,
# each under its own time limit. Usage (on the device, repo root):  bash benchmarks/device_run.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
export PYTHONUNBUFFERED=1 XLA_FLAGS=--xla_gpu_triton_gemm_any=true JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
filter() { grep -v -i "import.*warp"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
timeout 150 python3 experiments/controller_only.py --episodes 256 --out "$OUT/controller_only.json" 2>&1 | filter | tail -n 7
timeout 200 python3 -m mjx_jump.train --size gpu --preset residual --seed 0 --iterations 3 --out /tmp/ars_smoke 2>&1 \
  | filter | tr '\r' '\n' | grep -v "ARS: *0%" | tail -n 5
cp /tmp/ars_smoke/progress.csv "$OUT/ars_smoke_progress.csv" 2>/dev/null || true
timeout 150 python3 benchmarks/throughput.py --envs 4096 16384 --steps 100 --repeats 2 --out "$OUT/throughput.json" 2>&1 | filter
