#!/usr/bin/env bash
# Issue 19: a learned policy's success on 100 demos of each Square strategy
# alone, so that Square's mixtures have a known reliable and a known
# unreliable strategy. Per strategy: collect 100 scripted demos (seeds 0-99),
# train the `cpu` scale's policy (Diffusion Policy `resmlp`, STEPS steps,
# seed 0), evaluate its last checkpoint on EPISODES episodes (seeds 2000000+,
# the same for every strategy). Resumable: each stage is skipped when done.
#   tools/square_strategies.sh [STEPS] [EPISODES]     (needs `make square-setup`)
# Records: evidence/square/strategies/STRATEGY-STEPS.json (eval --json).
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-20000}
EPISODES=${2:-100}
BIN=${DEMO_SCORE_BIN:-target/release/demo-score}
OUT=evidence/square/strategies
WORK=runs/square-strategies
mkdir -p "$OUT" "$WORK"
OBS=observation.eef_pos,observation.eef_quat,observation.gripper_qpos,observation.object
for s in ${STRATEGIES:-handle-center handle-far unaligned}; do
  rec="$OUT/$s-$STEPS.json"
  [ -s "$rec" ] && { echo "$s: done ($rec)"; continue; }
  demos="$WORK/$s/demos"
  [ -d "$demos" ] || nice "$BIN" collect --task square --strategy "$s=100" --seed 0 --out "$demos"
  nice "$BIN" train --data "$demos" --obs "$OBS" --policy diffusion --preset resmlp \
    --steps "$STEPS" --checkpoints 1 --seed 0 --out "$WORK/$s/train-$STEPS"
  nice "$BIN" eval --run "$WORK/$s/train-$STEPS" --task square --episodes "$EPISODES" --json > "$rec.tmp"
  mv "$rec.tmp" "$rec"
  echo "$s: $(cat "$rec")"
done
