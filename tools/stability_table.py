#!/usr/bin/env python3
"""Render the pre-registered stability test (docs/experiments.md, 2026-12-22,
"does the keep set's stability predict a miss?") from the records: per ALOHA
evidence run with a stability curation (the `stability` sweep of
experiments/curation-followups-aloha.toml: MIXTURE/seedS/sweep/stability),
its agreement across rollout subsamples, the paper-rule verdict, base,
the recommended output (demo-score-demos) and `random`, the outcome (a gain:
at least 5 points over base and not below random), the prediction (a gain
exactly when agreement >= 0.80) and whether the run counts (the two runs the
threshold was chosen from do not; neither do no-signal verdicts, nor the
`even` runs, whose outcomes were known when the test was registered: their
stability is measured only when a later phase, the oracle, brings their
rollouts back onto a machine).
Usage: tools/stability_table.py [EVIDENCE] > docs/results/stability-aloha.md
"""
import json
import pathlib
import sys

THRESHOLD = 0.80
# The runs the threshold was read from (not units of the test).
CHOSEN_FROM = {("center100_steep100_off3-50", 0), ("center100_steep100_off3-50", 1)}
# Runs finished before the test was registered (their outcomes were known).
BEFORE = {"even"}

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "evidence")
rows, right, counted, above = [], 0, 0, 0
for f in sorted((root / "aloha-insertion" / "cpu").glob("*/seed*/sweep/stability/scores.json")):
    mix, seed = f.parts[-5], int(f.parts[-4].removeprefix("seed"))
    run = f.parents[2] / "results.json"
    if not run.exists():
        continue
    summary = json.load(open(f))["summary"]
    agreement = summary["stability"]["agreement"]
    verdict = summary["signal"]["verdict"]
    rate = {r["method"]: 100 * r["success"]["rate"] for r in json.load(open(run))["results"]}
    base, kept, rnd = rate["base"], rate["demo-score-demos"], rate["random"]
    gain = kept >= base + 5 and kept >= rnd
    predicted = agreement >= THRESHOLD
    # Why a run is not a unit of the test (None: it is one).
    left_out = (
        "threshold read from it" if (mix, seed) in CHOSEN_FROM
        else "finished before the test" if mix in BEFORE
        else "no signal" if verdict == "no-signal"
        else None
    )
    if left_out is None:
        counted += 1
        right += gain == predicted
        above += predicted
    rows.append(
        f"| {mix} | {seed} | {100 * agreement:.1f}% | {verdict} | {base:.1f} | {kept:.1f} "
        f"({kept - base:+.1f}) | {rnd:.1f} | {'gain' if gain else 'no gain'} | "
        f"{'gain' if predicted else 'no gain'} | {'yes' if left_out is None else f'no ({left_out})'} |"
    )

# The title and the line naming the records are the page's
# (experiments/analyses-aloha.toml).
print("| mixture | seed | agreement | verdict | base | kept demos (Δ) | random | outcome | predicted | counted |")
print("|---|---|---|---|---|---|---|---|---|---|")
print("\n".join(rows))
print(
    f"\nPredicted right on {right} of {counted} counted runs ({above} at or above "
    f"{THRESHOLD:.2f}, {counted - above} below)."
)
