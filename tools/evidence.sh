#!/usr/bin/env bash
# Every pre-registered evidence run, in order: gap-reach, then ALOHA.
# Resumable; start it in the background:  setsid nohup tools/evidence.sh &
set -u
cd "$(dirname "$0")/.."
tools/evidence_gap_reach.sh
tools/evidence_aloha.sh
