#!/usr/bin/env bash
# The paper's "rollouts needed" ablation on the finished ALOHA evidence runs
# (evidence issue, item 3): the run's curation redone on a seeded subsample of
# 10 rollouts per checkpoint (`demo-score-10`, the pipeline's own variant),
# with the run's demos, base policy and rollouts hard-linked. Curation only by
# default (keep rates, skill, AUROC, verdict beside the 100-rollout curation);
# with RETRAIN=1 also retrain demo-score-10 and evaluate it on the run's
# evaluation seeds. Into evidence/rollouts-needed/ (records committed, as for
# the evidence runs: run.json, results.json, eval/*.json and the 10-rollout
# curation's scores.json); `tools/rules_table.py evidence/rollouts-needed`
# renders the keep rates, `bench render --root
# evidence/rollouts-needed/aloha-insertion/cpu` the success.
# Usage: tools/rollouts_needed_aloha.sh   (DEMO_SCORE_BIN: the evidence run's binary)
set -u
cd "$(dirname "$0")/.."
. tools/lib.sh
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
SRC=evidence/aloha-insertion/cpu
OUT=evidence/rollouts-needed
nodes=(curate/demo-score-10)
[ "${RETRAIN:-0}" = 1 ] && nodes+=(train/demo-score-10 eval/demo-score-10 report)
for run in "$SRC"/*/seed*; do
  [ -f "$run/results.json" ] && [ -d "$run/base" ] && [ -d "$run/rollouts" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  to="$OUT/aloha-insertion/cpu/$m/seed$s"
  link_run "$run" "$to"
  for node in "${nodes[@]}"; do
    echo "=== $m seed $s node $node $(date -u)"
    nice -n 19 "$BIN" bench --task aloha-insertion --scale cpu --mixture "$m" \
      --seeds $((s + 1)) --methods base,demo-score-10 --out "$OUT" \
      --run "$m/seed$s" --node "$node" || echo "FAILED: $node"
  done
done
