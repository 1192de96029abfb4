#!/usr/bin/env bash
# The pre-registered "every demo and light rollouts when there is no signal"
# run (docs/experiments.md, 2026-12-22): demo-score-light-rollouts with
# `--on-no-signal keep-all` beside base, on the units whose paper-rule
# curation said "no signal". gap-reach quick all-reliable and
# mostly-unreliable (seeds 0-4 are run; the units are the no-signal seeds,
# the others are reported and not counted), then ALOHA cpu `even` seed 2.
# Each is run from scratch in its own root, as --curate-arg changes the
# curation: the base policy and rollouts are seeded as in the evidence run,
# and the paper's rule is read from the evidence run's records. Niced to 10,
# so it goes before the evidence run (niced to 19). Resumable.
# Usage: tools/no_signal_light.sh   (DEMO_SCORE_BIN: a frozen release binary)
set -u
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
OUT=evidence/no-signal-light
mkdir -p runs "$OUT"
nice -n 10 "$BIN" bench --task gap-reach --scale quick --mixture all-reliable,mostly-unreliable \
  --seeds 5 --methods base,demo-score-light-rollouts --curate-arg=--on-no-signal=keep-all \
  --out "$OUT" || echo "FAILED: gap-reach"
echo "=== gap-reach done $(date -u)"
# ALOHA even seed 2 alone (--seeds 3 would run seeds 0 and 1 as well): its
# nodes one by one, in the plan's order (upstream first).
ALOHA=(--task aloha-insertion --scale cpu --mixture even --seeds 3
  --methods base,demo-score-light-rollouts --curate-arg=--on-no-signal=keep-all --out "$OUT")
nodes=$("$BIN" bench "${ALOHA[@]}" --plan | python3 -c '
import json, sys
run = [r for r in json.load(sys.stdin)["runs"] if r["run"] == "even/seed2"][0]
print("\n".join(n["id"] for n in run["graph"]["nodes"]))')
for node in $nodes; do
  echo "=== aloha even seed 2 node $node $(date -u)"
  nice -n 10 "$BIN" bench "${ALOHA[@]}" --run even/seed2 --node "$node" \
    || { echo "FAILED: aloha even seed 2 $node"; break; }
done
echo "=== no-signal-light done $(date -u)"
