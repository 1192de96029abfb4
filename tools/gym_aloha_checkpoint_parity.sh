#!/usr/bin/env bash
# A trained ALOHA checkpoint in the built-in aloha-insertion and in gym-aloha's
# own AlohaInsertion-v0 through the bridge (python:gym_envs.aloha:insertion_state),
# on the same episode seeds: success rate with its 90% interval in each, and how
# many episodes end the same way. Prints one JSON object.
# Usage: tools/gym_aloha_checkpoint_parity.sh RUN [EPISODES] [CHECKPOINT]
#   (after `make setup` and a release build; RUN is a training run folder)
set -eu
cd "$(dirname "$0")/.."
RUN=${1:?usage: tools/gym_aloha_checkpoint_parity.sh RUN [EPISODES] [CHECKPOINT]}
N=${2:-200}
CKPT=${3:-last}
BIN=${DEMO_SCORE_BIN:-./target/release/demo-score}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
for env in aloha-insertion python:gym_envs.aloha:insertion_state; do
  name=$([ "$env" = aloha-insertion ] && echo native || echo bridged)
  /usr/bin/time -f "%e" -o "$OUT/$name.seconds" \
    "$BIN" rollout --run "$RUN" --checkpoint "$CKPT" --env "$env" --episodes "$N" \
    --seed 2000000 --out "$OUT/$name" >&2
done
.venv/bin/python - "$OUT" "$RUN" "$CKPT" <<'PY'
import json, math, sys
import pyarrow.parquet as pq, glob

out, run, ckpt = sys.argv[1:]

def outcomes(name):
    ok = {}
    for f in sorted(glob.glob(f"{out}/{name}/data/**/*.parquet", recursive=True)):
        t = pq.read_table(f, columns=["episode_index", "next.success"]).to_pydict()
        for e, s in zip(t["episode_index"], t["next.success"]):
            ok[e] = ok.get(e, False) or bool(s)
    return [ok[e] for e in sorted(ok)]

def wilson90(k, n):
    z = 1.6448536269514722
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [round(100 * (c - h), 1), round(100 * (c + h), 1)]

a, b = outcomes("native"), outcomes("bridged")
assert len(a) == len(b), (len(a), len(b))
sec = lambda n: float(open(f"{out}/{n}.seconds").read())
print(json.dumps({
    "run": run, "checkpoint": ckpt, "episodes": len(a), "first_seed": 2000000,
    "native": {"success": round(100 * sum(a) / len(a), 1), "ci90": wilson90(sum(a), len(a)), "seconds": sec("native")},
    "bridged": {"success": round(100 * sum(b) / len(b), 1), "ci90": wilson90(sum(b), len(b)), "seconds": sec("bridged")},
    "same_outcome": sum(x == y for x, y in zip(a, b)),
}, indent=1))
PY
