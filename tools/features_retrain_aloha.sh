#!/usr/bin/env bash
# Does seeing the object poses give a better policy? Retrains Demo-SCORE's kept
# demos (`demo-score-demos`) with the classifier on the robot state and the
# object poses, standardised (tools/features_aloha.sh's `objects-norm`), on a
# finished ALOHA evidence run's own demos, base policy and rollouts, and
# evaluates it on the same evaluation seeds, so that it pairs with that run's
# base and its default `demo-score-demos` (docs/experiments.md, "which
# features see the grasp?"). Where the run's stage files are on this machine,
# its demos, base, rollouts and base evaluation are hard-linked into
# evidence/features-retrain/MIXTURE/seedS (the pipeline never writes into
# them) and only the curation, one training and one evaluation run; where they
# are not, the base is trained again and checked against the record
# (reproduced.json). Resumable: rerun the same command.
# Usage: tools/features_retrain_aloha.sh MIXTURE SEED   (BIN: default the
#        evidence runs' frozen runs/bin/demo-score-75fc23d)
set -eu
cd "$(dirname "$0")/.."
BIN=${BIN:-runs/bin/demo-score-75fc23d}
run=evidence/aloha-insertion/cpu/$1/seed$2
out=evidence/features-retrain/$1/seed$2
[ -f "$run/run.json" ] || { echo "$run: needs a finished bench run (run.json)" >&2; exit 1; }
mkdir -p "$out/eval"
# Where the run's stage files went with another machine, the pipeline trains
# the base policy and its rollouts again from the run's seed and config, and
# the check at the end says whether they reproduced the record (the pairing
# with the run's default `demo-score-demos` holds only if they did).
linked=1
if [ -d "$run/rollouts" ] && [ -d "$run/base/checkpoints" ] && [ -d "$run/eval/base" ]; then
  for d in demos base rollouts; do [ -e "$out/$d" ] || cp -al "$run/$d" "$out/$d"; done
  [ -e "$out/eval/base.json" ] || { cp -al "$run/eval/base" "$out/eval/base"; cp -al "$run/eval/base.json" "$out/eval/base.json"; }
elif [ ! -d "$out/base" ]; then
  linked=0
  echo "$run: base policy and rollouts not on disk; training them again from the run's seed and config" >&2
fi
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
# Fields a later binary wrote into the run's record (the oracle phase rewrites
# run.json) that the frozen binary does not know: left out where they hold the
# behaviour the run had, refused otherwise.
LATER = {"on_no_signal": "threshold", "stability": 0, "stability_fraction": 0.8}
for k, x in cur.items():
    if k == "threshold":
        continue  # the default (gamma), as in the run
    if k in LATER:
        if x != LATER[k]:
            sys.exit(f"{sys.argv[1]}: curate.{k} = {x!r}, which the frozen binary cannot run")
        continue
    if x is None:
        continue
    lines.append(f"{k} = {v(x)}")
open(sys.argv[2], "w").write("\n".join(lines) + "\n")
PY
nice -n 19 "$BIN" pipeline --config "$out.toml" --out "$out" "${@:3}"
# The base policy's rollouts against the run's record: the same successes at
# every checkpoint, or the pairing does not hold (written beside the results).
python3 - "$run/run.json" "$out/run.json" "$out/reproduced.json" "$linked" <<'PY'
import json, sys
rec = json.load(open(sys.argv[1]))["rollouts_per_checkpoint"]
new = json.load(open(sys.argv[2]))["rollouts_per_checkpoint"]
same = [(a["step"], a["successes"]) for a in rec] == [(b["step"], b["successes"]) for b in new]
out = {"base_linked_from_run": sys.argv[4] == "1", "rollouts_reproduced": same,
       "recorded": rec, "this_run": new}
json.dump(out, open(sys.argv[3], "w"), indent=2)
print(f"{sys.argv[2]}: rollouts {'reproduce' if same else 'DO NOT reproduce'} the run's record "
      f"({[a['successes'] for a in rec]} vs {[b['successes'] for b in new]})")
PY
