#!/usr/bin/env bash
# One GPU call (issues 5 and 7): every experiment that needs the trained residual, each under its own limit, by
# priority; outputs land in OUTDIR/results.tgz (the device returns at most 8 files: unpack it, copy the files to
# experiments/results/ and commit). About 9 minutes in all on one H100.
# Usage (device, repo root):  [MJX_JUMP_REVISION=<commit>] bash benchmarks/device_experiments.sh RUN_DIR OUTDIR
#   RUN_DIR: a training run (as written by python -m mjx_jump.train; unpack residual_s0.tgz first).
set -uo pipefail
RUN=${1:?training run directory}
OUT=${2:?output folder}
R="$OUT/results"
mkdir -p "$R"
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
# Issue 7: robustness under the paper's conditions, 100 trials per task and condition.
timeout 330 python3 experiments/robustness.py --checkpoint "$RUN" --trials 100 --out "$R" 2>&1 | filter | tail -n 25
# Issue 5: figures and capability with the policy beside the controller alone.
timeout 60 python3 experiments/fig_omni.py --checkpoint "$RUN" --out "$R/fig_omni" 2>&1 | filter | tail -n 3
timeout 60 python3 experiments/fig_jump_turn.py --checkpoint "$RUN" --out "$R/fig_jump_turn" 2>&1 | filter | tail -n 3
timeout 60 python3 experiments/fig_pitch_backward.py --checkpoint "$RUN" --out "$R/fig_pitch_backward" 2>&1 \
  | filter | tail -n 3
timeout 60 python3 experiments/fig_contacts.py --checkpoint-ours "$RUN" --out "$R/fig_contacts" 2>&1 | filter | tail -n 3
timeout 120 python3 experiments/capability.py --checkpoint "$RUN" --trials 100 --out "$R/capability" 2>&1 \
  | filter | tail -n 8
tar -czf "$OUT/results.tgz" -C "$OUT" results && rm -rf "$R" && ls -l "$OUT/results.tgz"
