#!/usr/bin/env bash
# The training half of docs/experiments.md's "does LibTorch's CPU code path
# change a policy?": gap-reach quick base policies under each CPU code path,
# into runs/isa/<path>/. Compare with tools/weights_compare.py and the
# rollout counts in each run.json. Binary: DEMO_SCORE_BIN (79c8264 there; a
# binary from cbc77ec on pins the AVX2 paths itself unless
# DEMO_SCORE_NATIVE_KERNELS=1).
set -u
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
run() { # NAME SEEDS ENV...
  local name=$1 seeds=$2; shift 2
  env "$@" nice -n 19 "$BIN" bench --task gap-reach --scale quick --mixture all-reliable \
    --seeds "$seeds" --methods base --out "runs/isa/$name" > "runs/isa/$name.log" 2>&1
}
mkdir -p runs/isa
run unset 3 DEMO_SCORE_NATIVE_KERNELS=1
run default 3 DEMO_SCORE_NATIVE_KERNELS=1 ATEN_CPU_CAPABILITY=default
run avx2 3 DEMO_SCORE_NATIVE_KERNELS=1 ATEN_CPU_CAPABILITY=avx2
for v in COMPATIBLE AVX AVX2; do run "mkl-$v" 1 DEMO_SCORE_NATIVE_KERNELS=1 "MKL_CBWR=$v"; done
