#!/usr/bin/env bash
# Every pre-registered evidence run, in order: gap-reach, then ALOHA.
# Resumable; start it in the background:  setsid nohup tools/evidence.sh &
set -u
cd "$(dirname "$0")/.."
# Freeze the binary once for the whole run (see DEMO_SCORE_BIN in each script).
if [ -z "${DEMO_SCORE_BIN:-}" ]; then
  mkdir -p runs/bin
  export DEMO_SCORE_BIN="runs/bin/demo-score-$(git rev-parse --short HEAD)"
  [ -x "$DEMO_SCORE_BIN" ] || cp target/release/demo-score "$DEMO_SCORE_BIN"
fi
tools/evidence_gap_reach.sh
tools/evidence_aloha.sh
