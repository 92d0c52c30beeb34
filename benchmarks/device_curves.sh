#!/usr/bin/env bash
# One GPU call (issue 5, learning curves): ARS training of each preset in PRESETS with 3 seeds batched in one
# program (`python -m mjx_jump.train --seeds 0 1 2`), each preset time-boxed to MINUTES (compile included), then
# the runs archived as OUTDIR/curves.tgz (the device returns at most 8 files). Unpack it here and plot:
#   tar -xzf curves.tgz && python experiments/fig_learning_curves.py --runs residual=curves/residual/s0,... \
#       policy_only=curves/policy_only/s0,... e2e=curves/e2e/s0,... --controller-only RETURN
# Usage (device, repo root):  [PRESETS="residual policy_only e2e"] [MINUTES=3] [EXTRA_SET="k=v ..."] \
#                              [MJX_JUMP_REVISION=<commit>] bash benchmarks/device_curves.sh OUTDIR
set -uo pipefail
OUT=${1:?output folder}
MIN=${MINUTES:-3}
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
C="$OUT/curves"
mkdir -p "$C"
for P in ${PRESETS:-residual policy_only e2e}; do
  t0=$(date +%s)
  timeout $((MIN * 60 + 90)) python3 -m mjx_jump.train --size gpu --preset "$P" --seeds 0 1 2 --iterations 1000 \
    --time-limit "$MIN" --checkpoint-every 5 --keep 2 --no-progress --out "$C/$P" \
    --set ars.num_directions=256 ars.top_directions=128 ${EXTRA_SET:-} 2>&1 | filter | grep -v "^\[train\] iter" \
    | tail -n 6
  tail -n 2 "$C/$P/s0/progress.csv" | cut -c1-160
  echo "[device_curves] $P: $(( $(date +%s) - t0 )) s"
  rm -rf "$C/$P"/s*/tb  # TensorBoard duplicates progress.csv; keep the archive small
  tar -czf "$OUT/curves.tgz" -C "$OUT" curves  # after every preset: a later timeout keeps the earlier ones
done
ls -l "$OUT/curves.tgz"; rm -rf "$C"
