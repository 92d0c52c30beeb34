#!/usr/bin/env bash
# The owed GPU runs, by priority, in one call: any call that gets a machine does the most valuable work first.
# Each step runs under its own timeout and writes its outputs to OUT as it finishes (at most 8 files come back, so
# each step archives what it makes). Usage on the device, from the repo root, with the wheels carried in .whl/:
#   STEPS="caps_capability train" BUDGET_S=560 bash benchmarks/device_owed.sh "$OUT"
# BENCHMARKS.md, "Owed GPU runs", gives the priority over calls; `train` takes what is left of BUDGET_S.
# The wheels (git-ignored .whl/), fetched once per checkout on a machine with pip:
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
#     --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
#     --platform manylinux2014_x86_64 --platform any -d .whl mujoco==3.17.0 mujoco-mjx==3.17.0 glfw pyopengl \
#     websockets trimesh tensorboardX
set -uo pipefail
OUT=${1:?output folder}
source "$(dirname "${BASH_SOURCE[0]}")/device_env.sh"
W=/tmp/owed  # each step writes into $W/<step>/, shipped as $OUT/<step>.tgz
t_start=$(date +%s)
left() { echo $(( ${BUDGET_S:-570} - ($(date +%s) - t_start) )); }
run_step() {  # name, timeout (s), command...: skipped when less than its timeout is left
  local name=$1 limit=$2; shift 2
  if [ "$(left)" -lt "$limit" ]; then echo "[owed] skip $name: $(left) s left, needs $limit"; return; fi
  echo "[owed] === $name (timeout $limit s) at +$(( $(date +%s) - t_start )) s"
  mkdir -p "$W/$name"
  timeout "$limit" "$@" 2>&1 | filter | tee "$W/$name/log.txt" | tail -n 25
  echo "[owed] $name rc=${PIPESTATUS[0]} at +$(( $(date +%s) - t_start )) s"
  tar -czf "$OUT/$name.tgz" -C "$W" "$name"  # one file per step: at most 8 files come back
}
for s in ${STEPS:-limit_forward limit_yaw}; do
  case $s in
    limit_forward) run_step $s $(( ${LIMIT_S:-170} + 40 )) python3 experiments/physical_limit.py --size gpu \
                     --objective forward --time-limit ${LIMIT_S:-170} --out "$W/$s/physical_limit_forward.json" ;;
    limit_yaw)     run_step $s $(( ${LIMIT_S:-135} + 35 )) python3 experiments/physical_limit.py --size gpu \
                     --objective yaw --time-limit ${LIMIT_S:-135} --out "$W/$s/physical_limit_yaw.json" ;;
    limit_lateral) run_step $s $(( ${LIMIT_S:-135} + 35 )) python3 experiments/physical_limit.py --size gpu \
                     --objective lateral --time-limit ${LIMIT_S:-135} --out "$W/$s/physical_limit_lateral.json" ;;
    caps_capability) run_step $s 150 python3 experiments/capability.py --trials 100 --jumps-per-trial 3 \
                     --distances 0.2 0.4 0.6 0.8 1.0 1.2 1.5 --turns 0.785 1.571 2.0 --swings --preset versatile \
                     --batch 4096 --out "$W/$s/capability_controller_only_versatile" ;;
    caps_table1)   run_step $s 120 python3 -m mjx_jump.evaluate --preset versatile --trials 100 \
                     --out "$W/$s/controller_only_versatile" ;;
    caps_versatility) run_step $s 240 python3 experiments/versatility.py --preset versatile --trials 100 \
                     --batch 4096 --out "$W/$s/versatility" ;;
    caps_versatility_gd)  # a candidate variant on the continuous protocol (the long jump-turn governor; RESULTS.md, "hazard map")
                     run_step $s 240 python3 experiments/versatility.py --preset versatile --trials 100 \
                     --batch 4096 --protocols continuous --set accel.govern_speed=0.7 accel.govern_yaw_from=0.5 \
                     accel.govern_yaw_full=1.5 --out "$W/$s/versatility_gd" ;;
    qp_throughput) run_step $s 240 python3 benchmarks/throughput.py --envs 4096 16384 --only both --steps 200 \
                     --repeats 2 --out "$W/$s/throughput_default.json" ;;
    qp_throughput_polish) run_step $s 240 python3 benchmarks/throughput.py --envs 4096 16384 --only both \
                     --steps 200 --repeats 2 --preset admm_active_set --out "$W/$s/throughput_active_set.json" ;;
    qp_throughput_fast) run_step $s 240 python3 benchmarks/throughput.py --envs 4096 16384 --only both \
                     --steps 200 --repeats 2 --set wbc.qp_polish=active_set_fast --out "$W/$s/throughput_active_set_fast.json" ;;
    qp_throughput_dual) run_step $s 240 python3 benchmarks/throughput.py --envs 4096 16384 --only both \
                     --steps 200 --repeats 2 --set wbc.qp_polish=dual --out "$W/$s/throughput_dual.json" ;;
    qp_kernel)  # the QP alone: XLA ADMM (+ active_set polish) vs the one-kernel form (impl=admm_kernel), blocks x warps
                     run_step $s 200 python3 benchmarks/qp_kernel_bench.py --batch 4096 16384 --polish active_set none \
                     --blocks 4 1 8 2 --warps 4 1 --matmul reduce dot --repeats 5 --out "$W/$s/qp_kernel.json" ;;
    qp_kernel_stack)  # the stack and env with the one-kernel QP + active_set polish, beside the default (XLA ADMM)
                     run_step $s 360 bash -c "python3 benchmarks/throughput.py --envs 4096 --only all --steps 200 \
                     --repeats 2 --set wbc.qp_impl=admm_kernel wbc.qp_polish=active_set \
                     --out $W/$s/throughput_kernel_active_set.json; \
                     python3 benchmarks/throughput.py --envs 4096 --only all --steps 200 --repeats 2 \
                     --out $W/$s/throughput_default.json" ;;
    qp_dual_stack)  # the stack with the dual finish both ways (XLA ADMM, then the one-kernel form), beside the
                    # default in the same run; the kernel last, since its Triton compile is the unknown (each its
                    # own timeout inside the step's, so a slow one leaves the others' json)
                     run_step $s 480 bash -c "timeout 120 python3 benchmarks/throughput.py --envs 4096 --only both \
                     --steps 200 --repeats 2 --out $W/$s/throughput_default.json; \
                     timeout 150 python3 benchmarks/throughput.py --envs 4096 --only both --steps 200 --repeats 2 \
                     --set wbc.qp_polish=dual --out $W/$s/throughput_dual_xla.json; \
                     timeout 200 python3 benchmarks/throughput.py --envs 4096 --only both --steps 200 --repeats 2 \
                     --set wbc.qp_impl=admm_kernel wbc.qp_polish=dual --out $W/$s/throughput_dual_kernel.json" ;;
    deploy_bench)  # the single-robot deploy latency on a second CPU (the device host's cores; JAX on CPU, one robot)
      run_step $s 240 bash -c "export JAX_PLATFORMS=cpu; python3 -m mjx_jump.deploy bundle --checkpoint \
        experiments/results/residual_plus --out $W/$s/B && python3 -m mjx_jump.deploy bench --bundle $W/$s/B \
        --ticks 10000 --json $W/$s/bench.json && python3 -m mjx_jump.deploy run --bundle $W/$s/B --seconds 10 \
        --compare-sim2sim --json $W/$s/run.json; lscpu > $W/$s/lscpu.txt" ;;
    train)  # the versatile policy and its learning curve (benchmarks/time_to_table.py: a Table-1 evaluation every
            # EVAL_EVERY iterations, the run's curve in its directory); resumable: RESUME_FROM=DIR (an unpacked
            # earlier train.tgz's train/versatile) continues the run, its clock and its curve
      R="$W/$s/versatile"; mkdir -p "$W/$s"; RES=""
      if [ -n "${RESUME_FROM:-}" ]; then cp -r "$RESUME_FROM" "$R"; RES="--resume"; fi
      if [ "$(left)" -lt 240 ]; then echo "[owed] skip $s: $(left) s left, needs 240"; continue; fi
      run_step $s $(( $(left) - 20 )) python3 benchmarks/time_to_table.py --preset versatile --size gpu_versatile \
        --seed 0 --criterion accuracy --keep-training --eval-every ${EVAL_EVERY:-5} --trials ${EVAL_TRIALS:-100} \
        --extra-tasks 0,0,1.571 --max-iterations 2000 --run-dir "$R" --out "$W/$s/time_to_table.json" \
        --max-minutes "$(awk "BEGIN{print ($(left) - 110) / 60}")" $RES ;;
    *) echo "[owed] unknown step $s" ;;
  esac
done
echo "[owed] done at +$(( $(date +%s) - t_start )) s"
