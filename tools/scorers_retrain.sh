#!/usr/bin/env bash
# The scorers' keep sets retrained (issue 38; pre-registered in
# docs/experiments.md, 2026-12-24): a bench over the same run folders as
# tools/scorers_curation.sh (its base policies and rollouts are reused), then
# each run's records (run.json, results.json, the curations' scores.json)
# copied to evidence/scorers-retrain/. Resumable; a run recorded whole is
# skipped. The page:
#   target/release/demo-score bench render --root evidence/scorers-retrain/gap-reach/quick \
#     --out docs/results/scorers-retrain-gap-reach.md
# To be folded into the experiment spec (issue 39).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-target/release/demo-score}
TASK=${TASK:-gap-reach}
SCALE=${SCALE:-quick}
MIXTURES=${MIXTURES:-even,few-unreliable,all-reliable,default,mostly-unreliable}
SEEDS=${SEEDS:-3}
WORK=${WORK:-runs/scorers}
METHODS=base,demo-score-demos,random,length,oracle,bagged-demos,rollout-similarity-demos,ensemble-demos,auto-demos
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
for mix in ${MIXTURES//,/ }; do
  nice "$BIN" bench --task "$TASK" --scale "$SCALE" --mixture "$mix" --seeds "$SEEDS" \
    --methods "$METHODS" --out "$WORK"
  for s in $(seq 0 $((SEEDS - 1))); do
    src=$WORK/$TASK/$SCALE/$mix/seed$s
    dst=evidence/scorers-retrain/$TASK/$SCALE/$mix/seed$s
    mkdir -p "$dst"
    cp "$src/run.json" "$src/results.json" "$dst/"
    # Each method's evaluation record (per-episode outcomes, a few KB): the
    # paired comparisons re-aggregate from them.
    mkdir -p "$dst/eval"
    cp "$src"/eval/*.json "$dst/eval/"
    for c in "$src"/curate/*/; do
      name=$(basename "$c")
      mkdir -p "$dst/curate/$name"
      cp "$c/scores.json" "$dst/curate/$name/"
    done
  done
done
