#!/usr/bin/env bash
# The curation-level follow-ups of every finished ALOHA evidence run
# (docs/experiments.md, "selection rules and rollout counts"): the selection
# rules re-curated (tools/selection_rules_aloha.sh), the rollouts-needed sweep
# (tools/rollouts_needed_sweep.py, k = 10, 25, 50, 75, 100, three draws),
# `curate --stability 4` on all rollouts, and which strategy each rollout
# follows (tools/rollout_strategies.py) with the label-free discriminant beside
# it (tools/visit_discriminant.py; seconds, so first: the rollouts are not
# tracked and go with the machine), then curate with other features
# (tools/features_aloha.sh). No policy is trained; each step is
# skipped where its output exists, so rerun it as runs finish. The outputs go to
# evidence/ (the small ones tracked: the tables re-render on any machine). Then
# (the `-evidence` pages: rules-aloha.md and rollouts-needed-aloha.md hold the
# `even` rows, whose inputs went with their machine):
#   tools/rules_table.py evidence/rules-aloha > docs/results/rules-aloha-evidence.md
#   tools/rollouts_needed_sweep.py --table evidence/rollouts-sweep/*.jsonl > docs/results/rollouts-needed-aloha-evidence.md
#   tools/stability_table.py evidence > docs/results/stability-aloha.md
#   tools/rollout_strategies.py --table evidence/rollout-strategies/*.json (below the header of docs/results/rollout-strategies-aloha.md)
#   tools/visit_discriminant.py --table evidence/visit-discriminant/*.json (below the header of docs/results/visit-discriminant-aloha.md)
#   tools/features_table.py (below the header of docs/results/features-aloha.md)
# Usage: tools/aloha_followups.sh   (DEMO_SCORE_BIN: the evidence run's binary
#        for the rules; the stability curation uses STABILITY_BIN, default
#        ./target/release/demo-score, since --stability is newer)
set -u
cd "$(dirname "$0")/.."
STABILITY_BIN=${STABILITY_BIN:-./target/release/demo-score}
mkdir -p evidence/rollouts-sweep evidence/stability evidence/rollout-strategies evidence/visit-discriminant
# A run's curation exists once all its rollouts do: no need to wait for its
# methods. Per run: which strategy each rollout follows and the label-free
# discriminant (seconds each), then curate with other features (about a minute
# each; a pre-registered test on `paper`).
for run in evidence/aloha-insertion/cpu/*/seed*; do
  [ -f "$run/curate/demo-score/scores.json" ] && [ -d "$run/rollouts" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  for tool in rollout_strategies visit_discriminant; do
    out="evidence/${tool//_/-}/$m-seed$s.json"
    [ -f "$out" ] && continue
    nice -n 15 .venv/bin/python "tools/$tool.py" "$run" "$out" > /dev/null \
      || echo "FAILED: $tool $m seed $s"
  done
  tools/features_aloha.sh "$m" "$s" || echo "FAILED: features $m seed $s"
done
# Stability first (a pre-registered test's unit, and the quickest), then the
# rules, then the sweep (which needs the Python package, `make python`): a
# session that ends early loses the least.
for run in evidence/aloha-insertion/cpu/*/seed*; do
  [ -f "$run/results.json" ] && [ -d "$run/rollouts" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  out="evidence/stability/$m-seed$s"
  [ -f "$out/scores.json" ] && continue
  rollouts=()
  for r in "$run"/rollouts/step_*; do rollouts+=(--rollouts "$r"); done
  nice -n 15 "$STABILITY_BIN" curate --demos "$run/demos" "${rollouts[@]}" --seed "$s" \
    --stability 4 --dry-run --out "$out" > "$out.log" 2>&1 || echo "FAILED: stability $m seed $s"
done
nice -n 15 tools/selection_rules_aloha.sh
for run in evidence/aloha-insertion/cpu/*/seed*; do
  [ -f "$run/results.json" ] && [ -d "$run/rollouts" ] || continue
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  nice -n 15 .venv/bin/python tools/rollouts_needed_sweep.py "$run" \
    "evidence/rollouts-sweep/$m-seed$s.jsonl" --k 100,10,25,50,75
done
