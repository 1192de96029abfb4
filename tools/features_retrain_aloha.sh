#!/usr/bin/env bash
# Does seeing the object poses give a better policy? Retrains Demo-SCORE's kept
# demos (`demo-score-demos`) with the classifier on the robot state and the
# object poses, standardised (tools/features_aloha.sh's `objects-norm`), on a
# finished ALOHA evidence run's own demos, base policy and rollouts, and
# evaluates it on the same evaluation seeds, so that it pairs with that run's
# base and its default `demo-score-demos` (docs/experiments.md, "which
# features see the grasp?"). The run's demos, base, rollouts and base
# evaluation are hard-linked into evidence/features-retrain/MIXTURE/seedS
# (the pipeline never writes into them); only the curation, one training and
# one evaluation run. Resumable: rerun the same command.
# Usage: tools/features_retrain_aloha.sh MIXTURE SEED   (BIN: default the
#        evidence runs' frozen runs/bin/demo-score-75fc23d)
set -eu
cd "$(dirname "$0")/.."
BIN=${BIN:-runs/bin/demo-score-75fc23d}
run=evidence/aloha-insertion/cpu/$1/seed$2
out=evidence/features-retrain/$1/seed$2
[ -f "$run/run.json" ] && [ -d "$run/rollouts" ] && [ -d "$run/base/checkpoints" ] \
  || { echo "$run: needs a finished bench run with its base policy and rollouts on disk" >&2; exit 1; }
mkdir -p "$out/eval"
for d in demos base rollouts; do [ -e "$out/$d" ] || cp -al "$run/$d" "$out/$d"; done
[ -e "$out/eval/base.json" ] || { cp -al "$run/eval/base" "$out/eval/base"; cp -al "$run/eval/base.json" "$out/eval/base.json"; }
# The run's own config, with the curation's features changed and two methods.
python3 - "$run/run.json" "$out.toml" <<'PY'
import json, sys
c = json.load(open(sys.argv[1]))["config"]
def v(x):
    return json.dumps(x)
lines = [f"{k} = {v(c[k])}" for k in
         ["task", "mixture", "policy", "preset", "steps", "checkpoints", "rollouts",
          "eval_episodes", "seed", "retrain", "threads"]]
lines.append('methods = ["base", "demo-score-demos"]')
cur = dict(c["curate"], features=["observation.state", "observation.environment_state"], normalize=True)
lines.append("[curate]")
for k, x in cur.items():
    if k == "threshold":
        continue  # the default (gamma), as in the run
    if x is None:
        continue
    lines.append(f"{k} = {v(x)}")
open(sys.argv[2], "w").write("\n".join(lines) + "\n")
PY
nice -n 19 "$BIN" pipeline --config "$out.toml" --out "$out" "${@:3}"
