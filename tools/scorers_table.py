#!/usr/bin/env python3
"""The scorers side by side, from the committed curation records.

Reads every `scores.json` under ROOT (evidence/scorers/TASK/SCALE/MIXTURE/seedS/,
written by tools/scorers_curation.sh) and prints a markdown page: per mixture and
scorer, the keep set's precision and recall against the oracle set (the demos of
the task's reliable strategies), the held-out check, the score's Spearman rho
with length, and what `auto` chose; then the pre-registered rule's count
(docs/experiments.md, 2026-12-24). Usage:

    python3 tools/scorers_table.py evidence/scorers > docs/results/scorers.md
"""
import json
import pathlib
import sys
from collections import defaultdict

# The strategies `demo-score tasks` marks reliable (the oracle's demos).
RELIABLE = {
    "gap-reach": {"wide", "wide-loop"},
    "aloha-insertion": {"peg-center", "high-meet"},
}
ORDER = ["demo-score", "bagged", "bagged π ≥ 0.7", "bagged π ≥ 0.9", "rollout-similarity", "mutual-info",
         "ensemble", "auto", "length", "random"]


def units(root):
    for p in sorted(pathlib.Path(root).glob("*/*/*/seed*/scores.json")):
        task, scale, mixture, seed = p.parts[-5:-1]
        yield task, scale, mixture, int(seed[4:]), json.loads(p.read_text())


def quality(keep, strategies, reliable):
    kept = [s for k, s in zip(keep, strategies) if k]
    good = sum(s in reliable for s in kept)
    total_good = sum(s in reliable for s in strategies)
    precision = good / len(kept) if kept else float("nan")
    recall = good / total_good if total_good else float("nan")
    return precision, recall


def recorded_rollouts(root, task, scale, mixture, seed):
    """The rollout success counts per checkpoint step of a committed run of
    the same unit (any evidence folder), or None."""
    evidence = pathlib.Path(root).parent
    for rj in sorted(evidence.glob(f"**/{task}/{scale}/{mixture}/seed{seed}/run.json")):
        if "scorers" in rj.parts:
            continue
        r = json.loads(rj.read_text())
        return {c["step"]: c["successes"] for c in r.get("rollouts_per_checkpoint", [])}, rj.parent
    return None


def reproduced(f, recorded):
    """Whether the unit's rollout sets (usable ones) have the recorded successes."""
    steps, _ = recorded
    for s in f["summary"]["readiness"]["sets"]:
        step = int(s["name"].rstrip("/").rsplit("step_", 1)[1])
        if steps.get(step) != s["successes"]:
            return False
    return True


def demo_auroc(scores, strategies, reliable):
    """AUROC of the demo scores for reliable against unreliable demos (ties half)."""
    pos = [x for x, s in zip(scores, strategies) if s in reliable]
    neg = [x for x, s in zip(scores, strategies) if s not in reliable]
    if not pos or not neg:
        return float("nan")
    wins = sum((p > q) + 0.5 * (p == q) for p in pos for q in neg)
    return wins / (len(pos) * len(neg))


def pct(x):
    return "–" if x != x else f"{100 * x:.0f}"


def mean(xs):
    xs = [x for x in xs if x == x]
    return sum(xs) / len(xs) if xs else float("nan")


def main(root):
    rows = defaultdict(lambda: defaultdict(list))
    per_unit = []
    for task, scale, mixture, seed, f in units(root):
        reliable = RELIABLE[task]
        strategies = [d.get("strategy") for d in f["demos"]]
        comp = f["scorers"]
        summary = f["summary"]["scorers"]
        checks = {s["scorer"]: s for s in summary["scorers"]}
        verdict = f["summary"]["signal"]["verdict"]
        unit = {"key": (task, scale, mixture, seed), "verdict": verdict, "auto": summary, "q": {}}
        rec = recorded_rollouts(root, task, scale, mixture, seed)
        unit["reproduced"] = None if rec is None else reproduced(f, rec)
        for s in comp["scorers"]:
            p, r = quality(s["keep"], strategies, reliable)
            h = checks[s["scorer"]].get("held_out")
            rho = s.get("length_spearman")
            if s["scorer"] == "demo-score":
                st = f["summary"].get("stability")
                agree = st["agreement"] if st else float("nan")
            elif s["scorer"] == "bagged":
                agree = s.get("halves_agreement", float("nan"))
            else:
                agree = float("nan")
            cell = rows[(task, scale, mixture)][s["scorer"]]
            cell.append((p, r, h["auroc"] if h else float("nan"), h["auroc_ci90"][0] if h else float("nan"),
                         rho if rho is not None else float("nan"),
                         demo_auroc(s["scores"], strategies, reliable), agree))
            if s["scorer"] == "bagged" and s.get("keep_frequency"):
                # The keep rule is an experiment: other frequencies, post hoc.
                for pi in (0.7, 0.9):
                    keep = [x >= pi - 1e-9 for x in s["keep_frequency"]]
                    pp, rr = quality(keep, strategies, reliable)
                    rows[(task, scale, mixture)][f"bagged π ≥ {pi}"].append(
                        (pp, rr) + (float("nan"),) * 5)
                    unit["q"][f"bagged π ≥ {pi}"] = (pp, rr)
            unit["q"][s["scorer"]] = (p, r)
        # auto's keep set is what the outputs hold: the demo rows' keep flags.
        p, r = quality([d["keep"] for d in f["demos"]], strategies, reliable)
        rows[(task, scale, mixture)]["auto"].append((p, r) + (float("nan"),) * 5)
        unit["q"]["auto"] = (p, r)
        share = sum(s in reliable for s in strategies) / len(strategies)
        unit["random_expected"] = share
        per_unit.append(unit)

    out = ["# Curation signals side by side", "",
           "Rendered by `python3 tools/scorers_table.py evidence/scorers` from the committed curation",
           "records (`tools/scorers_curation.sh`; the plan and the rule: docs/experiments.md, 2026-12-24).",
           "Precision and recall of each keep set against the oracle set (the demos of the task's",
           "reliable strategies), means over seeds; held-out: AUROC of the scorer's ranking of the",
           "held-out checkpoint's rollouts (first frames only), mean and mean lower bound of its 90%",
           "interval; ρ: Spearman with episode length; demos ranked: AUROC of the demo scores for the",
           "reliable strategies' demos against the others (strategy labels: evidence only, never read by",
           "a scorer). The ranking scorers keep as many demos as demo-score's γ; `auto` is the keep set",
           "the outputs hold. Agreement across rollout draws: demo-score's `--stability 4` (80% subsamples,",
           "own seeds), bagged's even bags against its odd bags (disjoint draws of halves). Nothing here",
           "was retrained.", ""]
    for key in sorted(rows):
        task, scale, mixture = key
        n = len(rows[key]["demo-score"])
        out += [f"## {task} `{scale}` `{mixture}` ({n} seeds)", "",
                "| scorer | demos ranked (AUROC, reliable vs not) | precision | recall | held-out AUROC | lower bound | ρ with length | keep sets agree across rollout draws |",
                "|---|---|---|---|---|---|---|---|"]
        for name in ORDER:
            cells = rows[key].get(name)
            if not cells:
                continue
            p, r, a, lo, rho, da, ag = (mean([c[i] for c in cells]) for i in range(7))
            out.append(f"| {name} | {'–' if da != da else f'{da:.3f}'} | {pct(p)}% | {pct(r)}% | {'–' if a != a else f'{a:.3f}'} | "
                       f"{'–' if lo != lo else f'{lo:.3f}'} | {'–' if rho != rho else f'{rho:+.2f}'} | "
                       f"{'–' if ag != ag else f'{100 * ag:.1f}%'} |")
        share = mean([u["random_expected"] for u in per_unit if u["key"][:3] == key])
        out.append(f"| (random, expected) | 0.500 | {pct(share)}% | | | | | |")
        out.append("")
        out.append("Per seed, `auto`'s choice: " + "; ".join(
            f"seed {u['key'][3]} ({u['verdict']}): "
            + ("every demo" if u["auto"]["kept_all"] else u["auto"]["chosen"])
            for u in per_unit if u["key"][:3] == key))
        out.append("")

    checked = [u for u in per_unit if u["reproduced"] is not None]
    same = sum(bool(u["reproduced"]) for u in checked)
    out += ["## Inputs", "",
            f"The base policies and rollouts were trained again for these records. {len(checked)} of "
            f"{len(per_unit)} units have a committed earlier run of the same mixture and seed; on {same} "
            "of them every rollout set's success count equals the recorded one"
            + ("" if same == len(checked) else
               " (differing: " + ", ".join(f"{u['key'][2]} seed {u['key'][3]}"
                                           for u in checked if not u["reproduced"]) + ")")
            + ".", ""]
    # The pre-registered rule's first half.
    informative = [u for u in per_unit if u["verdict"] == "informative"]
    out += ["## The rule's first half", "",
            f"Units where demo-score's verdict is informative: {len(informative)} of {len(per_unit)}. "
            "Per scorer: on how many of them its precision is above demo-score's, and its mean recall "
            "minus demo-score's (the default changes only at two thirds or more, and at most 10 points "
            "less recall, before any retraining).", "",
            "| scorer | precision above demo-score's | recall − demo-score's |", "|---|---|---|"]
    for name in ORDER[1:]:
        above, diffs = 0, []
        for u in informative:
            if name not in u["q"]:
                continue
            (p, r), (p0, r0) = u["q"][name], u["q"]["demo-score"]
            above += p == p and p0 == p0 and p > p0 + 1e-9
            diffs.append(r - r0)
        out.append(f"| {name} | {above} of {len(informative)} | {100 * mean(diffs):+.1f} points |")
    print("\n".join(out))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "evidence/scorers")
