#!/usr/bin/env bash
# The evidence issue's item 4, "when do rollouts help" (docs/experiments.md,
# pre-registered 2026-12-15): the three rollout variants (last checkpoint's
# rollouts only, rollouts at loss weight 0.25, rollouts above the kept demos'
# median score) beside demo-score, demo-score-demos, auto-il and base.
#   1. gap-reach, quick: even, default, few-unreliable x seeds 0-4, whole runs.
#   2. ALOHA insertion, cpu: the variants on each finished evidence run of
#      `even` and on `center100_steep100_off3-50` seed 0, with the run's demos,
#      base, rollouts, curation and the methods it already trained hard-linked,
#      so only the three variants are trained.
# Everything goes to evidence/rollouts-help/ (records committed, as for the
# evidence runs). Resumable: finished runs and nodes are skipped. Niced to 10,
# so it goes before the evidence run (niced to 19) when both run.
# Usage: tools/rollouts_help.sh   (DEMO_SCORE_BIN: the evidence run's binary)
set -u
cd "$(dirname "$0")/.."
. tools/lib.sh
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
OUT=evidence/rollouts-help
VARIANTS=(demo-score-last-rollouts demo-score-light-rollouts demo-score-strict-rollouts)
join() { local IFS=,; echo "$*"; }
mkdir -p runs "$OUT"

nice -n 10 "$BIN" bench --task gap-reach --scale quick --mixture even,default,few-unreliable \
  --seeds 5 --methods "$(join base auto-il demo-score demo-score-demos "${VARIANTS[@]}")" \
  --out "$OUT" || echo "FAILED: gap-reach"
echo "=== gap-reach done $(date -u)"

SRC=evidence/aloha-insertion/cpu
LINKED=(curate/demo-score train/auto-il train/demo-score train/demo-score-demos
  eval/auto-il eval/demo-score eval/demo-score-demos
  eval/auto-il.json eval/demo-score.json eval/demo-score-demos.json)
for run in "$SRC"/even/seed0 "$SRC"/even/seed1 "$SRC"/even/seed2 "$SRC"/center100_steep100_off3-50/seed0; do
  [ -f "$run/results.json" ] || { echo "=== $run: not finished, skipped"; continue; }
  m=$(basename "$(dirname "$run")"); s=${run##*seed}
  to="$OUT/aloha-insertion/cpu/$m/seed$s"
  methods=$(join base auto-il demo-score demo-score-demos "${VARIANTS[@]}")
  if grep -q demo-score-strict-rollouts "$to/results.json" 2>/dev/null; then
    echo "=== $m seed $s: finished"; continue
  fi
  if [ ! -d "$run/base" ] || [ ! -d "$run/curate/demo-score/demos" ]; then
    # The run's stage files are gone (a new machine): start the variants'
    # run from its committed records, and let bench train only the methods
    # they lack (after the base policy, its rollouts and the curation again,
    # which the report checks reproduce). Needs a binary at or after
    # a1ab520; 75fc23d would retrain every method.
    if [ -z "${RECORDS_BIN:-}" ]; then
      echo "=== $run: stage files gone; set RECORDS_BIN to a binary at or after a1ab520"; continue
    fi
    if [ ! -f "$to/run.json" ]; then
      for f in run.json results.json curate/demo-score/scores.json; do
        mkdir -p "$(dirname "$to/$f")"; cp "$run/$f" "$to/$f"
      done
      mkdir -p "$to/eval"; cp "$run"/eval/*.json "$to/eval/" 2>/dev/null
    fi
    echo "=== $m seed $s from its records $(date -u)"
    nice -n 10 "$RECORDS_BIN" bench --task aloha-insertion --scale cpu --mixture "$m" \
      --seeds $((s + 1)) --methods "$methods" --out "$OUT" || echo "FAILED: $m seed $s"
    continue
  fi
  if [ ! -d "$to" ]; then
    link_run "$run" "$to"
    for p in "${LINKED[@]}"; do
      [ -e "$run/$p" ] || continue
      mkdir -p "$(dirname "$to/$p")"
      cp -al "$run/$p" "$to/$p"
    done
  fi
  # The report after each variant (over the methods done so far, as the
  # report needs every method it lists evaluated), so that a session that
  # stops mid-way leaves records of the variants it finished.
  so_far=(base auto-il demo-score demo-score-demos)
  for v in "${VARIANTS[@]}"; do
    so_far+=("$v")
    for node in "train/$v" "eval/$v" report; do
      echo "=== $m seed $s node $node $(date -u)"
      nice -n 10 "$BIN" bench --task aloha-insertion --scale cpu --mixture "$m" \
        --seeds $((s + 1)) --methods "$(join "${so_far[@]}")" --out "$OUT" \
        --run "$m/seed$s" --node "$node" || echo "FAILED: $m seed $s $node"
    done
  done
done
echo "=== rollouts-help done $(date -u)"
