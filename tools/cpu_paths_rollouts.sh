#!/usr/bin/env bash
# The closed-loop half of docs/experiments.md's "does LibTorch's CPU code path
# change a policy?": the ALOHA evidence run's base checkpoints
# rolled out again on the rollout stage's episode seeds, four ways; then
# tools/rollout_compare.py against the recorded rollouts (runs/isa/aloha-compare.txt).
set -u
cd "$(dirname "$0")/.."
RUN=evidence/aloha-insertion/cpu/center100_off2-50_steep100/seed0
while [ ! -d $RUN/rollouts/step_0020000 ]; do sleep 20; done
BIN=${DEMO_SCORE_BIN:-runs/bin/demo-score-79c8264}
for step in 5000 10000 15000 20000; do
  seed=$((1000000 * (step + 1)))
  for v in unset default w1 pinned; do
    case $v in
      unset) env=(DEMO_SCORE_NATIVE_KERNELS=1);;
      default) env=(DEMO_SCORE_NATIVE_KERNELS=1 ATEN_CPU_CAPABILITY=default);;
      w1) env=(DEMO_SCORE_NATIVE_KERNELS=1 RAYON_NUM_THREADS=1);;
      pinned) env=(ATEN_CPU_CAPABILITY=avx2 MKL_CBWR=AVX2 ONEDNN_MAX_CPU_ISA=AVX2);;
    esac
    out=runs/isa/aloha/$v/step_$(printf %07d $step)
    [ -d $out ] && continue
    env "${env[@]}" nice -n 19 $BIN rollout --run $RUN/base --checkpoint $step --task aloha-insertion --episodes 100 --seed $seed --out $out > runs/isa/aloha-$v-$step.log 2>&1
  done
done
for step in 0005000 0010000 0015000 0020000; do
  .venv/bin/python tools/rollout_compare.py $RUN/rollouts/step_$step runs/isa/aloha/{unset,default,w1,pinned}/step_$step
done > runs/isa/aloha-compare.txt 2>&1
echo done > runs/isa/ALOHA_DONE
