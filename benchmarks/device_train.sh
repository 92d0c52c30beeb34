#!/usr/bin/env bash
# One GPU call (issues 4 and 6): time-boxed residual ARS training through benchmarks/time_to_table.py (a 100-trial
# Table-1 evaluation beside the controller alone every 5 iterations; the time until the paper's table is reached;
# resumable checkpoints in OUT/residual_s0), then `python -m mjx_jump.evaluate` of the final checkpoint.
# Set MJX_JUMP_REVISION=<commit> when running from an exported snapshot (no .git of its own), so the reports
# record the code that ran.
# Usage (device, repo root):  [TRAIN_MINUTES=6] [PRESET=residual|residual_plus] [EXTRA_SET="key=value ..."] [RESUME_FROM=RUN]
#   bash benchmarks/device_train.sh OUTDIR   (the run lands in OUTDIR/<PRESET>_s0.tgz)
set -uo pipefail
OUT=${1:?output folder}
MIN=${TRAIN_MINUTES:-6}
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
SET="ars.num_directions=512 ars.top_directions=256 ${EXTRA_SET:-}"
# qp.solve(impl="auto") dispatches with lax.platform_dependent (fused QP off CPU); if that fails on this
# platform, fall back to the library QP rather than lose the call.
if ! timeout 120 python3 - <<'PY' 2>&1 | filter
import jax, jax.numpy as jnp
from mjx_jump import qp
k = jax.random.split(jax.random.PRNGKey(0), 3)
M = jax.random.normal(k[0], (64, 12, 12)); P = M @ jnp.swapaxes(M, 1, 2) + jnp.eye(12)
q = jax.random.normal(k[1], (64, 12)); A = jax.random.normal(k[2], (64, 32, 12))
l, u = -jnp.ones((64, 32)), jnp.ones((64, 32))
sol = {i: jax.jit(jax.vmap(lambda *a, i=i: qp.solve(*a, impl=i)))(P, q, A, l, u) for i in ("auto", "fused", "library")}
d = float(jnp.max(jnp.abs(sol["auto"].x - sol["fused"].x))); e = float(jnp.max(jnp.abs(sol["auto"].x - sol["library"].x)))
print(f"[qp dispatch] {jax.devices()[0].device_kind}: |auto - fused| {d:.2e}, |auto - library| {e:.2e}")
assert d < 1e-5 and e < 1e-3
PY
then
  SET="$SET env.stack.wbc.qp_impl=library"; echo "[device_train] QP dispatch check failed: library QP"
fi
PRESET=${PRESET:-residual}
RUN="$OUT/${PRESET}_s0"
RESUME=""; if [ -n "${RESUME_FROM:-}" ]; then cp -r "$RESUME_FROM" "$RUN"; RESUME="--resume"; fi
t0=$(date +%s)
timeout $((MIN * 60 + 150)) python3 benchmarks/time_to_table.py --run-dir "$RUN" --out "$OUT/time_to_table.json" \
  --preset "$PRESET" --eval-every 5 --trials 100 --max-minutes "$MIN" --keep-training $RESUME --set $SET 2>&1 | filter | tail -n 60
echo "[device_train] training call wall $(( $(date +%s) - t0 )) s"
# The device returns files at most 16 folders deep; orbax checkpoints nest deeper: ship the run as one archive
# (unpack with `tar -xzf residual_s0.tgz`; `python -m mjx_jump.evaluate --checkpoint residual_s0` reads it).
tar -czf "$RUN.tgz" -C "$OUT" "${PRESET}_s0" && ls -l "$RUN.tgz"
timeout 240 python3 -m mjx_jump.evaluate --checkpoint "$RUN" --trials 100 --out "${RUN}_eval" 2>&1 \
  | filter | tail -n 30
