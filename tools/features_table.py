#!/usr/bin/env python3
"""Keep rates and signal of `curate` with other classifier features, beside the default.

Reads evidence/aloha-insertion/cpu/MIXTURE/seedS/sweep/VARIANT/scores.json
(the sweeps of experiments/curation-followups-aloha.toml: a curation with the
variant's features, on a bench run's own demos and rollouts) and, for the same run, the bench's own curation
evidence/aloha-insertion/cpu/MIXTURE/seedS/curate/demo-score/scores.json
(`default`: the robot state, not standardised). Prints one Markdown row per
run and variant: the verdict, the held-out AUROC, demos kept and each
strategy's keep rate. Variants:
  state-norm    --features observation.state --normalize
  objects-norm  --features observation.state,observation.environment_state --normalize

Usage: tools/features_table.py [EVIDENCE_DIR]   (default: evidence)
"""
import json
import sys
from pathlib import Path

VARIANTS = ["default", "state-norm", "objects-norm"]


def summary(path):
    return json.loads(path.read_text())["summary"]


def main(root):
    root = Path(root)
    runs = {}
    for v in VARIANTS[1:]:
        for f in sorted(root.glob(f"aloha-insertion/cpu/*/seed*/sweep/{v}/scores.json")):
            mixture, seed = f.parts[-5], int(f.parts[-4].removeprefix("seed"))
            runs.setdefault((mixture, seed), {})[v] = summary(f)
    if not runs:
        sys.exit(f"{root}/aloha-insertion/cpu: no */seed*/sweep/{{state,objects}}-norm/scores.json")
    print("| mixture | seed | features | verdict | AUROC [90%] | demos kept | keep rate per strategy |")
    print("|---|---|---|---|---|---|---|")
    for (mixture, seed), got in sorted(runs.items()):
        base = root / "aloha-insertion/cpu" / mixture / f"seed{seed}/curate/demo-score/scores.json"
        if not base.exists():
            sys.exit(f"{base}: missing (the bench's own curation of this run)")
        got["default"] = summary(base)
        for v in VARIANTS:
            if v not in got:
                continue
            s = got[v]
            sig = s["signal"]
            lo, hi = sig["auroc_ci90"]
            keep = ", ".join(
                f"`{k}` {round(100 * x['keep_rate'])}%" for k, x in sorted(s["demos_per_strategy"].items())
            )
            print(
                f"| `{mixture}` | {seed} | {v} | {sig['verdict']} | {sig['auroc']:.2f} [{lo:.2f}, {hi:.2f}] | "
                f"{s['demos_kept']}/{s['demos_total']} | {keep} |"
            )


if __name__ == "__main__":
    if len(sys.argv) > 2 or (len(sys.argv) == 2 and sys.argv[1].startswith("-")):
        sys.exit(__doc__)
    main(sys.argv[1] if len(sys.argv) == 2 else "evidence")
