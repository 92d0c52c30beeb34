#!/usr/bin/env bash
# One GPU call (issue 6): raw physics vs stack vs jumping env at 1024-32768 envs, the per-stage breakdown, kernel
# launches per step, and the QP-iteration / XLA command-buffer variants at 4096 envs; each run under its own limit.
# Usage (device, repo root):  bash benchmarks/device_perf.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
BASE=--xla_gpu_triton_gemm_any=true
export XLA_FLAGS=$BASE
filter() { grep -v -i "import.*warp"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
timeout 170 python3 benchmarks/throughput.py --envs 4096 16384 --only all --steps 200 --repeats 2 \
  --out "$OUT/throughput_all.json" 2>&1 | filter | tail -n 8
timeout 60 python3 benchmarks/kernel_count.py --envs 4096 --out "$OUT/kernels_4096.json" 2>&1 | filter | tail -n 4
timeout 80 python3 benchmarks/breakdown.py --envs 4096 --repeats 10 --out "$OUT/breakdown_4096.json" 2>&1 \
  | filter | tail -n 12
timeout 60 python3 benchmarks/throughput.py --envs 4096 --only full --steps 200 --repeats 2 \
  --set wbc.qp_iterations=12 --out "$OUT/throughput_qp12.json" 2>&1 | filter | tail -n 3
XLA_FLAGS="$BASE --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1" \
  timeout 80 python3 benchmarks/throughput.py --envs 4096 --only both --steps 200 --repeats 2 \
  --out "$OUT/throughput_cmdbuf.json" 2>&1 | filter | tail -n 3
timeout 90 python3 benchmarks/throughput.py --envs 1024 32768 --only both --steps 200 --repeats 2 \
  --out "$OUT/throughput_ends.json" 2>&1 | filter | tail -n 4
