#!/usr/bin/env bash
# `--on-no-signal keep-all` against the paper's rule on the two gap-reach
# mixtures where the evidence run's verdicts said "no signal"
# (docs/experiments.md, 2026-12-15): all-reliable (the same base policy and
# rollouts as the evidence run, hard-linked from evidence/ while its stage
# files are on this machine) and mostly-unreliable (rerun from scratch: its
# evidence stage files are gone). Seeds 0-4, methods base and
# demo-score-demos. Resumable. Log: runs/no-signal-log.txt.
# Usage: tools/no_signal_keep_all.sh   (after `make setup` and a release build)
set -u
cd "$(dirname "$0")/.."
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
SRC=evidence/gap-reach/quick
OUT=evidence/no-signal-keep-all
mkdir -p runs "$OUT"
for s in 0 1 2 3 4; do
  from="$SRC/all-reliable/seed$s"
  to="$OUT/gap-reach/quick/all-reliable/seed$s"
  if [ -d "$from/base" ] && [ ! -d "$to/base" ]; then
    mkdir -p "$to/eval"
    cp -al "$from/demos" "$from/base" "$from/rollouts" "$to/"
    cp -al "$from/eval/base.json" "$to/eval/"
    [ -d "$from/eval/base" ] && cp -al "$from/eval/base" "$to/eval/"
  fi
done
for m in all-reliable mostly-unreliable; do
  nice -n 19 "$BIN" bench --task gap-reach --scale quick --mixture "$m" --seeds 5 \
    --methods base,demo-score-demos --curate-arg=--on-no-signal=keep-all --out "$OUT" \
    >> runs/no-signal-log.txt 2>&1
  echo "=== $m done $(date -u)" >> runs/no-signal-log.txt
done
