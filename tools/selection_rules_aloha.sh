#!/usr/bin/env bash
# Issue 23's selection-rule comparison on the ALOHA evidence runs, first
# without retraining: every finished ALOHA run that still holds its demos and
# rollouts is re-curated with each rule (the paper's held-out BCE `loss`,
# `loss-refit`, `auc`), with the run's own curation options and seed, so the
# keep sets can be compared strategy by strategy. `tools/rules_table.py`
# renders the table from the scores.json files, which go to evidence/rules-aloha/
# (tracked, so the table re-renders on any machine). Resumable: a curation whose
# scores.json exists is skipped.
# Usage: tools/selection_rules_aloha.sh   (DEMO_SCORE_BIN: the evidence run's binary)
set -u
cd "$(dirname "$0")/.."
. tools/lib.sh
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
SRC=evidence/aloha-insertion/cpu
OUT=evidence/rules-aloha
for run in "$SRC"/*/seed*; do
  [ -f "$run/curate/demo-score/scores.json" ] || continue
  [ -d "$run/rollouts" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  rollouts=()
  for r in "$run"/rollouts/step_*; do rollouts+=(--rollouts "$r"); done
  for rule in loss loss-refit auc; do
    to="$OUT/$m/seed$s/$rule"
    [ -f "$to/scores.json" ] && continue
    mkdir -p "$(dirname "$to")"
    echo "=== $m seed $s rule $rule $(date -u)"
    nice -n 19 "$BIN" curate --demos "$run/demos" "${rollouts[@]}" --select "$rule" \
      --seed "$s" --out "$to" || echo "FAILED: $m seed $s $rule"
  done
done

# Then, with RETRAIN=1: where a rule's keep set differs from the paper's rule
# on the same run by at least 10 demos (5% of 200; decided before any
# retraining: smaller differences cost a policy each and say little), retrain demo-score-demos on it and evaluate it on the run's
# evaluation seeds (the base, demos and rollouts hard-linked from the run; one
# bench node at a time, so only that run is touched). The paper's rule is the
# evidence run's own demo-score-demos.
[ "${RETRAIN:-0}" = 1 ] || exit 0
same_keep() {
  python3 - "$1" "$2" <<'PY'
import json, sys
keep = lambda f: [d["keep"] for d in json.load(open(f))["demos"]]
differ = sum(a != b for a, b in zip(keep(sys.argv[1]), keep(sys.argv[2])))
sys.exit(0 if differ < 10 else 1)
PY
}
for run in "$SRC"/*/seed*; do
  [ -f "$run/results.json" ] && [ -d "$run/base" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  for rule in loss-refit auc; do
    f="$OUT/$m/seed$s/$rule/scores.json"
    [ -f "$f" ] || continue
    same_keep "$f" "$OUT/$m/seed$s/loss/scores.json" && continue
    to="evidence/rules/$rule/aloha-insertion/cpu/$m/seed$s"
    link_run "$run" "$to"
    for node in curate/demo-score train/demo-score-demos eval/demo-score-demos report; do
      echo "=== retrain $m seed $s rule $rule node $node $(date -u)"
      nice -n 19 "$BIN" bench --task aloha-insertion --scale cpu --mixture "$m" \
        --seeds $((s + 1)) --methods base,demo-score-demos "--curate-arg=--select=$rule" \
        --out "evidence/rules/$rule" --run "$m/seed$s" --node "$node" || echo "FAILED: $node"
    done
  done
done
