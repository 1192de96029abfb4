#!/usr/bin/env bash
# The pre-registered ALOHA run of docs/experiments.md (2026-12-15): four
# mixtures x seeds 0-2 x base, auto-il, demo-score, demo-score-demos and the
# random and length controls at the cpu scale (72 policies, about 8 min each
# on 2 cores), then the oracle on seed 0 of each mixture. Resumable: rerun it
# and finished stages are skipped, and a run whose committed records
# (evidence/.../seedS/run.json) show it finished is skipped whole, on any
# machine. Runs niced; the log goes to runs/evidence-log-aloha.txt.
# Usage: tools/evidence_aloha.sh   (after `make setup` and tools/frozen_bins.sh;
#        DEMO_SCORE_BIN and DEMO_SCORE_ORACLE_BIN as that script prints)
set -u
cd "$(dirname "$0")/.."
# A frozen copy of the binary (DEMO_SCORE_BIN), so that rebuilding during a
# multi-hour run cannot change the method halfway through.
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
mkdir -p runs evidence
MIXTURES=even,center100_steep100_off3-50,center100_off2-50_steep100,paper
# One seed at a time (--seeds S+1: the seeds below S are finished and
# skipped), so that each run is recorded whole before the next starts.
# Seeds 0..S of mixture M all recorded whole (run.json with a result for each
# of the six methods)? Checked here, not left to the binary: once the oracle
# phase's newer binary has rewritten a run.json (adding the curation fields it
# knows), 75fc23d no longer parses it, would take the run as not started, and
# would train it again. So the oracle may touch a mixture only after its three
# seeds are done (as below; by hand too).
recorded() {
  python3 - "$1" "$2" <<'PY'
import json, sys
m, s = sys.argv[1], int(sys.argv[2])
six = {"base", "auto-il", "demo-score", "demo-score-demos", "random", "length"}
for seed in range(s + 1):
    try:
        run = json.load(open(f"evidence/aloha-insertion/cpu/{m}/seed{seed}/run.json"))
        open(f"evidence/aloha-insertion/cpu/{m}/seed{seed}/results.json").close()
    except OSError:
        sys.exit(1)
    if not six <= {r["method"] for r in run["results"]}:
        sys.exit(1)
PY
}
# The benchmark's aggregate (results.{json,md,csv} over every mixture): 75fc23d
# rewrites it after each run without the paired comparisons whose per-episode
# outcomes are gone (`even`'s), so it is set aside before each run, put back
# after it, and written again by the newer binary, which keeps those figures
# and adds the new run's.
AGG=evidence/aloha-insertion/cpu
KEPT=runs/aggregate-kept
set_aside() {
  mkdir -p "$KEPT"
  for f in results.json results.md results.csv; do
    [ -f "$AGG/$f" ] && cp "$AGG/$f" "$KEPT/$f"
  done
}
aggregate_again() {
  # Without the newer binary the old one's aggregate is the only one with the new run.
  [ -n "${DEMO_SCORE_ORACLE_BIN:-}" ] || return 0
  for f in results.json results.md results.csv; do
    [ -f "$KEPT/$f" ] && cp "$KEPT/$f" "$AGG/$f"
  done
  "$DEMO_SCORE_ORACLE_BIN" bench --task aloha-insertion --scale cpu --mixture "$MIXTURES" --seeds 3 \
    --methods base,auto-il,demo-score,demo-score-demos,random,length --out evidence \
    --aggregate-only > /dev/null 2>> runs/evidence-log-aloha.txt
}
for m in ${MIXTURES//,/ }; do
  for s in 0 1 2; do
    recorded "$m" "$s" && continue
    set_aside
    # A run that fails (a missing file, not a miss) stops the script: the
    # next seed would fail the same way, and the oracle must not start.
    nice -n 19 "$BIN" bench --task aloha-insertion --scale cpu --mixture "$m" --seeds $((s + 1)) \
      --methods base,auto-il,demo-score,demo-score-demos,random,length \
      --out evidence >> runs/evidence-log-aloha.txt 2>&1 ||
      { aggregate_again; echo "=== $m seed $s failed $(date -u); stopped" >> runs/evidence-log-aloha.txt; exit 1; }
    aggregate_again
  done
done
# The curation follow-ups (no training) of each run whose rollouts are on this
# machine, after the oracle below: the issue's required runs come first, and
# the oracle leaves the other seeds' stage files where they are.
followups() {
  DEMO_SCORE_BIN="$BIN" STABILITY_BIN="${DEMO_SCORE_ORACLE_BIN:-$BIN}" \
    tools/aloha_followups.sh >> runs/evidence-log-aloha.txt 2>&1
}
# The features retrain on one `paper` seed (at the end, below), skipped once
# it has recorded whether its base reproduced.
features_retrain() {
  [ -f "evidence/features-retrain/paper/seed$1/reproduced.json" ] && return 0
  tools/features_retrain_aloha.sh paper "$1" >> runs/evidence-log-aloha.txt 2>&1 \
    || echo "=== features retrain paper seed $1 failed $(date -u)" >> runs/evidence-log-aloha.txt
}
for m in ${MIXTURES//,/ }; do
  recorded "$m" 2 || { echo "=== $m is not recorded whole; no oracle" >> runs/evidence-log-aloha.txt; exit 1; }
done
echo "=== aloha 3 seeds done $(date -u)" >> runs/evidence-log-aloha.txt
# The oracle on seed 0: one method more on runs recorded whole, whose stage
# files may be gone (a new machine). A binary from before bench completed a
# run from its records (75fc23d among them) retrains all six methods there,
# and trained the Demo-SCORE methods on a curation folder that was not there
# (recorded as "kept no demos"); a later one trains the oracle alone, after
# the base policy and its rollouts again (the report checks they reproduce).
# The oracle's own training is the same in both.
ORACLE_BIN=${DEMO_SCORE_ORACLE_BIN:?set DEMO_SCORE_ORACLE_BIN to a frozen binary built at or after the commit that added bench completing a run from its records}
nice -n 19 "$ORACLE_BIN" bench --task aloha-insertion --scale cpu --mixture "$MIXTURES" --seeds 1 \
  --methods base,auto-il,demo-score,demo-score-demos,random,length,oracle \
  --out evidence >> runs/evidence-log-aloha.txt 2>&1
echo "=== aloha oracle done $(date -u)" >> runs/evidence-log-aloha.txt
followups
echo "=== aloha follow-ups done $(date -u)" >> runs/evidence-log-aloha.txt
# After the pre-registered runs: `demo-score-demos` with the object poses among
# the classifier's features, on each `paper` seed's own base policy and rollouts
# (docs/experiments.md, "which features see the grasp?"). A seed whose stage
# files went with another machine trains its base again and records whether it
# reproduced (reproduced.json). Seed 2 first: it ran last, so its stage files
# are the likeliest to still be on this machine.
for s in 2 0 1; do features_retrain "$s"; done
echo "=== aloha features retrain done $(date -u)" >> runs/evidence-log-aloha.txt
