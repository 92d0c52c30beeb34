#!/usr/bin/env bash
# The diagnostic GPU runs of a session, in one call (device time is counted while a machine is held), by
# priority, each under its own time limit. Usage (on the device, repo root):  bash benchmarks/device_run.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
timeout 150 python3 experiments/controller_only.py --episodes 256 --out "$OUT/controller_only.json" 2>&1 | filter | tail -n 12
timeout 150 python3 benchmarks/breakdown.py --envs 4096 --repeats 10 --out "$OUT/breakdown_4096.json" 2>&1 | filter | tail -n 15
timeout 200 python3 -m mjx_jump.train --size gpu --preset residual --seed 0 --iterations ${ARS_SMOKE_ITERS:-3} \
  --set ars.num_directions=${ARS_N:-512} ars.top_directions=${ARS_B:-256} --no-progress --out /tmp/ars_smoke 2>&1 \
  | filter | tail -n 8
cp /tmp/ars_smoke/progress.csv "$OUT/ars_smoke_progress.csv" 2>/dev/null || true
