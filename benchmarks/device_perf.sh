#!/usr/bin/env bash
# One GPU call (issue 6), by priority, each run under its own limit (compiles on the GPU take 20-50 s each; each
# mode's limits add up to at most 560 s, under the device's 600 s per call): raw physics vs stack vs jumping env at
# 4096 envs with the defaults, the per-stage breakdown (each stage's time, launches and while trips).
# BEFORE=DIR (default run): also the stack's throughput from DIR, an exported tree of an older commit (git archive),
# right after this tree's, for a before/after on the same card in the same call.
# VARIANTS=1: GPU kernel counts, raw vs stack at 1024 / 16384 / 32768, the interior-point QP at 4096, and the trained
# policy's Table 1 with the ADMM QP (RUN, default experiments/results/residual, which stores the interior point);
# VARIANTS=2: XLA command buffers (WHILE/CONDITIONAL captured in CUDA graphs).
# Extra stack overrides: SET="wbc.qp_iterations=12 ..." (throughput, breakdown, kernel counts).
# Usage (device, repo root):  [VARIANTS=1|2] [RUN=DIR] [BEFORE=DIR] bash benchmarks/device_perf.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
BASE=--xla_gpu_triton_gemm_any=true
export XLA_FLAGS=$BASE
IPM="wbc.qp_impl=auto wbc.qp_warm_start=False"
if [ -z "${VARIANTS:-}" ]; then
  timeout 150 python3 benchmarks/throughput.py --envs 4096 --only all --steps 200 --repeats 2 ${SET:+--set $SET} \
    --out "$OUT/throughput_4096.json" 2>&1 | filter | tail -n 4
  if [ -n "${BEFORE:-}" ]; then
    (cd "$BEFORE" && PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" timeout 90 python3 benchmarks/throughput.py \
      --envs 4096 --only full --steps 200 --repeats 2 --out "$OUT/throughput_before_4096.json" 2>&1 | filter | tail -n 2)
  fi
  # each stage compiles on its own (about 20-40 s each): 100 s was too short on 2026-12-14, 121 s on the H200
  timeout 230 python3 benchmarks/breakdown.py --envs 4096 --repeats 10 ${SET:+--set $SET} \
    --out "$OUT/breakdown_4096.json" 2>&1 | filter | tail -n 12
elif [ "${VARIANTS}" = 1 ]; then
  timeout 120 python3 benchmarks/kernel_count.py --envs 4096 ${SET:+--set $SET} --out "$OUT/kernels_4096.json" 2>&1 \
    | filter | tail -n 4
  timeout 200 python3 benchmarks/throughput.py --envs 1024 16384 32768 --only both --steps 200 --repeats 2 ${SET:+--set $SET} \
    --out "$OUT/throughput_sizes.json" 2>&1 | filter | tail -n 5
  # the interior-point QP (the default until 2026-12-14), same card, same call
  timeout 120 python3 benchmarks/throughput.py --envs 4096 --only full --steps 200 --repeats 2 --set $IPM ${SET:-} \
    --out "$OUT/throughput_ipm_4096.json" 2>&1 | filter | tail -n 2
  timeout 120 python3 -m mjx_jump.evaluate --checkpoint "${RUN:-experiments/results/residual}" --trials 100 \
    --set env.stack.wbc.qp_impl=admm env.stack.wbc.qp_warm_start=True --out "$OUT/eval_admm" 2>&1 | filter \
    | grep -A 8 "^| Task" | head -n 9
else
  XLA_FLAGS="$BASE --xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1" \
    timeout 150 python3 benchmarks/throughput.py --envs 4096 --only all --steps 200 --repeats 2 ${SET:+--set $SET} \
    --out "$OUT/throughput_cmdbuf.json" 2>&1 | filter | tail -n 4
fi
