#!/usr/bin/env python3
"""Compare two curations of one run's demos (two `scores.json`): how many demos
keep the same flag, each strategy's keep count in both, the Spearman rank
correlation of the demo scores, and each curation's signal verdict. Used for
a second draw of a base policy (evidence/rebase/), where the same seed did not
reproduce the base, to say how much of a keep set the base policy's draw
decides.
Usage: tools/rebase_compare.py A/scores.json B/scores.json [LABEL_A LABEL_B] > PAGE.md
"""
import json
import sys


def ranks(values):
    """Average ranks (ties share the mean rank), as Spearman's rho needs."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    out = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for k in range(i, j + 1):
            out[order[k]] = (i + j) / 2
        i = j + 1
    return out


def pearson(x, y):
    n = len(x)
    mx, my = sum(x) / n, sum(y) / n
    sxy = sum((a - mx) * (b - my) for a, b in zip(x, y))
    sxx = sum((a - mx) ** 2 for a in x)
    syy = sum((b - my) ** 2 for b in y)
    return sxy / (sxx * syy) ** 0.5


def main():
    if len(sys.argv) not in (3, 5):
        sys.exit(__doc__)
    a, b = (json.load(open(p)) for p in sys.argv[1:3])
    labels = sys.argv[3:5] if len(sys.argv) == 5 else ["A", "B"]
    da, db = a["demos"], b["demos"]
    if [d["episode_index"] for d in da] != [d["episode_index"] for d in db]:
        sys.exit(f"{sys.argv[1]} and {sys.argv[2]}: the demos differ (episode indices)")
    same = sum(x["keep"] == y["keep"] for x, y in zip(da, db))
    rho = pearson(ranks([d["score"] for d in da]), ranks([d["score"] for d in db]))
    command = " ".join(["tools/rebase_compare.py"] + [f'"{x}"' if " " in x else x for x in sys.argv[1:]])
    print("# Two curations of the same demos\n")
    print(f"Rendered by `{command}`; do not edit by hand.\n")
    print(f"| | {labels[0]} | {labels[1]} |")
    print("|---|---|---|")
    for s in sorted({d.get("strategy") or "?" for d in da}):
        n = sum((d.get("strategy") or "?") == s for d in da)
        ka = sum(d["keep"] for d in da if (d.get("strategy") or "?") == s)
        kb = sum(d["keep"] for d in db if (d.get("strategy") or "?") == s)
        print(f"| `{s}` kept | {ka}/{n} | {kb}/{n} |")
    for c, lab in ((a, labels[0]), (b, labels[1])):
        sig = c["summary"]["signal"]
        lo, hi = sig["auroc_ci90"]
        c["_sig"] = f"{sig['verdict']} (skill {sig['skill']:.3f}, AUROC {sig['auroc']:.3f} [{lo:.3f}, {hi:.3f}])"
    print(f"| signal | {a['_sig']} | {b['_sig']} |")
    print(
        f"\nSame keep flag on {same} of {len(da)} demos ({100 * same / len(da):.1f}%); "
        f"Spearman ρ of the demo scores {rho:+.2f}."
    )


if __name__ == "__main__":
    main()
