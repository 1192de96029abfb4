#!/usr/bin/env bash
# curate with other classifier features on one ALOHA evidence run's own demos and
# rollouts (docs/experiments.md, "which features see the grasp?"): the robot state
# standardised (state-norm), and with the object poses (objects-norm). Nothing is
# trained on the keep sets; --dry-run writes only scores. Render the table with
# tools/features_table.py. Skips a variant whose scores.json exists.
# Usage: tools/features_aloha.sh MIXTURE SEED   (BIN: the binary, default the
#        frozen runs/bin/demo-score-79c8264 that made the committed rows)
set -u
cd "$(dirname "$0")/.."
BIN=${BIN:-runs/bin/demo-score-79c8264}
run=evidence/aloha-insertion/cpu/$1/seed$2
[ -d "$run/rollouts" ] || { echo "$run/rollouts: missing (the rollouts stay on the machine that made them)" >&2; exit 1; }
rollouts=(); for r in "$run"/rollouts/step_*; do rollouts+=(--rollouts "$r"); done
mkdir -p evidence/features-aloha
for v in state-norm objects-norm; do
  out=evidence/features-aloha/$1-seed$2-$v
  [ -f "$out/scores.json" ] && continue
  case $v in
    state-norm) f=(--features observation.state --normalize);;
    objects-norm) f=(--features observation.state,observation.environment_state --normalize);;
  esac
  nice -n 19 "$BIN" curate --demos "$run/demos" "${rollouts[@]}" --seed "$2" "${f[@]}" --dry-run --out "$out" > "$out.log" 2>&1 \
    || { echo "FAILED: $out (see $out.log)" >&2; exit 1; }
done
