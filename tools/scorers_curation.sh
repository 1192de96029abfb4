#!/usr/bin/env bash
# Every scorer on the same base policy and rollouts, curation level (issue 38;
# pre-registered in docs/experiments.md, 2026-12-24). Per mixture × seed: the
# bench's own demos, base and rollout nodes (the same seeds as a bench run),
# then `curate --scorer auto --compare-scorers --stability 4 --dry-run` with
# the run's seed;
# the unit's scores.json (every scorer's per-demo scores and keep flags, the
# held-out checks, auto's choice) is kept under evidence/scorers/. Resumes:
# a unit whose record exists is skipped. The table:
#   python3 tools/scorers_table.py evidence/scorers > docs/results/scorers.md
# To be folded into the experiment spec (issue 39).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-target/release/demo-score}
TASK=${TASK:-gap-reach}
SCALE=${SCALE:-quick}
MIXTURES=${MIXTURES:-even,few-unreliable,mostly-unreliable,all-reliable,default}
SEEDS=${SEEDS:-5}
WORK=${WORK:-runs/scorers}
PY=${PYTHON:-python3}
for mix in ${MIXTURES//,/ }; do
  for s in $(seq 0 $((SEEDS - 1))); do
    rec=evidence/scorers/$TASK/$SCALE/$mix/seed$s
    [ -f "$rec/scores.json" ] && { echo "$mix seed $s: recorded"; continue; }
    bench=("$BIN" bench --task "$TASK" --scale "$SCALE" --mixture "$mix" --seeds "$SEEDS" --methods demo-score-demos --out "$WORK")
    nodes=$("${bench[@]}" --plan | "$PY" -c '
import json, sys
plan = json.load(sys.stdin)
run = sys.argv[1]
for r in plan["runs"]:
    if r["run"] == run:
        for n in r["graph"]["nodes"]:
            if n["stage"] in ("demos", "base", "rollouts"):
                print(n["id"])' "$mix/seed$s")
    for node in $nodes; do
      echo "$mix seed $s: $node"
      nice "${bench[@]}" --run "$mix/seed$s" --node "$node" > /dev/null
    done
    dir=$WORK/$TASK/$SCALE/$mix/seed$s
    args=()
    # As the pipeline's curate node: the checkpoints whose rollouts have both outcomes.
    for r in $(ls -d "$dir"/rollouts/step_* | sort); do
      both=$("$BIN" inspect "$r" --json | "$PY" -c '
import json, sys
l = json.load(sys.stdin)["labels"]
print(int(l["success"] > 0 and l["failure"] > 0))')
      [ "$both" = 1 ] && args+=(--rollouts "$r")
    done
    tmp=$(mktemp -d)
    nice "$BIN" curate --demos "$dir/demos" "${args[@]}" --out "$tmp/curated" \
      --scorer auto --compare-scorers --stability 4 --dry-run --seed "$s" > "$tmp/printout.txt" 2>&1 \
      || { cat "$tmp/printout.txt"; exit 1; }
    mkdir -p "$rec"
    cp "$tmp/curated/scores.json" "$rec/scores.json.tmp" && mv "$rec/scores.json.tmp" "$rec/scores.json"
    grep -E "^  [a-z-]+ +kept|^choice" "$tmp/printout.txt" || true
    rm -rf "$tmp"
  done
done
