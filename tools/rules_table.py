#!/usr/bin/env python3
"""Render curations as a Markdown table from their scores.json files (every
one under ROOT): per curation, the chosen (checkpoint, epoch), held-out BCE,
skill, AUROC with its interval, verdict, gamma, and the keep rate of every
strategy. Used for the ALOHA selection-rule comparison (the select-* sweeps of
experiments/curation-followups-aloha.toml; page by experiments/analyses-aloha.toml).
Usage: tools/rules_table.py [ROOT]   (default: evidence/aloha-insertion/cpu)
"""
import json
import pathlib
import sys

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "evidence/aloha-insertion/cpu")
rows = []
# ROOT/MIXTURE/seedS/sweep/select-RULE/scores.json: the selection-rule sweeps
# of experiments/curation-followups-aloha.toml.
for f in sorted(root.glob("*/seed*/sweep/select-*/scores.json")):
    mix, seed, rule = f.parts[-5], f.parts[-4], f.parts[-2].removeprefix("select-")
    s = json.load(open(f))["summary"]
    ch = s["chosen"]
    sig = s.get("signal") or {}
    keep = ", ".join(
        f"{k} {v['kept']}/{v['kept'] + v['dropped']}"
        for k, v in sorted(s["demos_per_strategy"].items())
    )
    ckpt = pathlib.Path(ch["name"]).name
    auc = sig.get("auroc")
    lo, hi = (sig.get("auroc_ci90") or [None, None])[:2]
    auc_s = f"{auc:.3f} [{lo:.3f}, {hi:.3f}]" if auc is not None and lo is not None else "–"
    skill = sig.get("skill")
    rows.append(
        f"| {mix} | {seed[4:]} | {rule} | {ckpt}, {ch['epoch']} | {ch['held_out_loss']:.4f} | "
        f"{skill:.3f} | {auc_s} | {sig.get('verdict', '–')} | {s['gamma']:.3f} | {keep} |"
        if skill is not None
        else f"| {mix} | {seed[4:]} | {rule} | {ckpt}, {ch['epoch']} | {ch['held_out_loss']:.4f} | – | {auc_s} | – | {s['gamma']:.3f} | {keep} |"
    )
print("| mixture | seed | curation | chosen (checkpoint, epoch) | held-out BCE | skill | AUROC [90%] | verdict | γ | kept per strategy |")
print("|---|---|---|---|---|---|---|---|---|---|")
print("\n".join(rows))
