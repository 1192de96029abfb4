#!/usr/bin/env bash
# Issue 23's selection-rule comparison with retraining, on the finished
# gap-reach evidence runs: the same base policy, rollouts and evaluation
# seeds (hard-linked from evidence/, which must still hold the stage files), re-curated with each alternative
# rule, then demo-score-demos retrained and evaluated. The paper's rule
# (loss) is the evidence run's own demo-score-demos. Resumable.
# Usage: tools/selection_rules.sh   (after experiments/gap-reach-quick.toml has run the mixtures)
set -u
cd "$(dirname "$0")/.."
. tools/lib.sh
# A frozen copy of the binary (DEMO_SCORE_BIN), so that rebuilding during a
# multi-hour run cannot change the method halfway through.
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
SRC=evidence/gap-reach/quick
for rule in loss-refit auc; do
  for m in even default few-unreliable; do
    for s in 0 1 2 3 4; do
      from="$SRC/$m/seed$s"
      to="runs/rules/$rule/gap-reach/quick/$m/seed$s"
      { [ -f "$from/results.json" ] && [ -d "$from/base" ]; } || continue
      link_run "$from" "$to"
    done
    nice -n 19 "$BIN" bench --task gap-reach --scale quick --mixture "$m" --seeds 5 \
      --methods base,demo-score-demos "--curate-arg=--select=$rule" --out "runs/rules/$rule" \
      >> runs/rules/log.txt 2>&1
  done
done
