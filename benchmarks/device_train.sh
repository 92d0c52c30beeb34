#!/usr/bin/env bash
# One GPU call: controller-only acceptance (issue 3), time-boxed residual ARS training (resumable), and the
# success-rate evaluation of the trained policy beside the controller alone (issue 4).
# Usage (device, repo root):  [TRAIN_MINUTES=5] [RESUME_FROM=runs/residual_s0] bash benchmarks/device_train.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
MIN=${TRAIN_MINUTES:-5}
export PYTHONUNBUFFERED=1 XLA_FLAGS=--xla_gpu_triton_gemm_any=true JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
filter() { grep -v -i "import.*warp"; }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$OUT/gpu.txt"
if [ -z "${SKIP_CONTROLLER:-}" ]; then
  timeout 120 python3 experiments/controller_only.py --episodes 256 --out "$OUT/controller_only.json" 2>&1 | filter | tail -n 7
fi
RUN="$OUT/residual_s0"; RESUME=""
if [ -n "${RESUME_FROM:-}" ]; then cp -r "$RESUME_FROM" "$RUN"; RESUME="--resume"; fi
t0=$(date +%s)
timeout $((MIN * 60 + 90)) python3 -m mjx_jump.train --size gpu --preset residual --seed 0 \
  --set ars.num_directions=512 ars.top_directions=256 --checkpoint-every 5 --time-limit "$MIN" --no-progress \
  $RESUME --out "$RUN" 2>&1 | filter | tail -n 40
echo "[device_train] training call wall $(( $(date +%s) - t0 )) s"
timeout 240 python3 -m mjx_jump.evaluate --checkpoint "$RUN" --trials 100 --out "$OUT/residual_s0_eval" 2>&1 \
  | filter | tail -n 30
