#!/usr/bin/env bash
# The pre-registered gap-reach run of docs/experiments.md (2026-12-15): every
# named mixture × seeds 0-4 × every method with the random, length and oracle
# controls, at the quick scale. Resumable: rerun it and finished stages are
# skipped, and a run whose records (evidence/.../seedS/run.json, committed)
# show it finished is skipped whole, on any machine. Runs niced; the log goes
# to runs/evidence-log.txt.
#
# even, default, few-unreliable and mostly-unreliable finished (binary
# 765c233) before the evidence records were tracked; their tables are
# docs/results/gap-reach-quick.md and their raw records went with that
# machine, so this script runs the one mixture left.
# Usage: tools/evidence_gap_reach.sh   (after `make setup` and a release build)
set -u
cd "$(dirname "$0")/.."
# A frozen copy of the binary (DEMO_SCORE_BIN), so that rebuilding during a
# multi-hour run cannot change the method halfway through.
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
mkdir -p runs evidence
for m in all-reliable; do
  nice -n 19 "$BIN" bench --task gap-reach --scale quick --mixture "$m" --seeds 5 \
    --methods base,auto-il,rcp,loss-weight,demo-score,demo-score-demos,demo-score-chunk,demo-score-traj,demo-score-no-cv,random,length,oracle \
    --out evidence >> runs/evidence-log.txt 2>&1
  echo "=== $m done $(date -u)" >> runs/evidence-log.txt
done
