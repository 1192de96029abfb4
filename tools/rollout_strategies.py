#!/usr/bin/env python3
"""Which demonstrated strategy does each rollout follow, and how often does it succeed?

Scripted demos carry strategy labels (`demo_score/strategy` in LeRobot's episode
metadata); a policy's rollouts do not. This tool attributes every rollout to the
strategy of its nearest demos and counts, per checkpoint, how many rollouts follow
each strategy and how many of those succeed. It answers the question behind issue
16's keep-rate target ("where the rollouts visit them"): Demo-SCORE can only learn
that a strategy fails if the policy's rollouts try it.

The attribution uses the frames after the peg is lifted (its height above
LIFTED m: the strategies differ in how the arms hold and carry it). Each frame is
the robot state and the objects' poses, standardised by the demos' frames; a
linear discriminant of the demos' strategies (fitted on those frames) projects
them, an episode is the mean of its projected frames, and it takes the strategy
of the nearest class centre. The attribution is checked on the demos by 5-fold
cross-validation over episodes (printed with its confusions). A rollout that
never lifts the peg is counted apart. The choice is forced: a rollout between
two strategies goes to the nearer, so the median distance of rollouts and of
demos to their centres is printed too (a policy's rollouts are looser than a
script's demos). A second table places the rollouts attributed to either of two
strategies on the line between their centres (0 at the first's, 1 at the
second's; the demos' own 5–95% ranges are printed) and counts successes by
position: whether rollouts that drift toward a strategy fail more often.

Usage: tools/rollout_strategies.py RUN_DIR OUT.json
       tools/rollout_strategies.py --table OUT.json [OUT.json ...]
RUN_DIR is a bench run (`demos/` and `rollouts/step_*/`, LeRobot v3). The first
form measures and writes every rollout's attribution to OUT.json (small: commit
it, the rollouts are not) and prints its tables; `--table` prints the Markdown
tables from such files. Needs numpy and pyarrow (.venv has both).
"""
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

LIFTED = 0.03
FOLDS = 5
FEATURES = ["observation.state", "observation.environment_state"]
PEG_Z = 14 + 2  # environment_state[2], the peg's height, after the 14 robot dims


def read_lerobot(root, features=FEATURES, lifted=LIFTED):
    """(frames per episode [list of frames x dims, maybe empty], success per
    episode, strategy per episode or None) of a LeRobot v3 dataset: the
    `features` concatenated, on the frames where the peg is above `lifted` m
    (every frame when `lifted` is None; otherwise `features` must start with
    FEATURES, whose PEG_Z column is the peg's height)."""
    files = sorted(Path(root, "data").glob("chunk-*/file-*.parquet"))
    if not files:
        sys.exit(f"{root}: no data/chunk-*/file-*.parquet (a LeRobot v3 dataset?)")
    if lifted is not None and features[: len(FEATURES)] != FEATURES:
        raise ValueError(f"selecting lifted frames needs the features {FEATURES}")
    cols = features + ["episode_index", "next.success"]
    frames = {}
    for f in files:
        missing = [c for c in cols if c not in pq.read_schema(f).names]
        if missing:
            sys.exit(f"{f}: no column {missing[0]}")
        t = pq.read_table(f, columns=cols)
        ep = t.column("episode_index").to_numpy()
        ok = t.column("next.success").to_numpy(zero_copy_only=False)
        x = np.concatenate(
            [np.asarray(t.column(c).to_pylist(), dtype=np.float64) for c in features], axis=1
        )
        for e in np.unique(ep):
            m = ep == e
            sel = x[m] if lifted is None else x[m][x[m][:, PEG_Z] > lifted]
            prev = frames.get(int(e))
            if prev is not None:
                sel, oks = np.concatenate([prev[0], sel]), prev[1] or bool(ok[m].any())
            else:
                oks = bool(ok[m].any())
            frames[int(e)] = (sel, oks)
    strategies = read_strategies(root)
    order = sorted(frames)
    if strategies is not None:
        for e in order:
            if e not in strategies:
                sys.exit(f"{root}: episode {e} has no demo_score/strategy in meta/episodes")
    return (
        [frames[e][0] for e in order],
        np.asarray([frames[e][1] for e in order]),
        [strategies[e] for e in order] if strategies is not None else None,
    )


def read_strategies(root):
    files = sorted(Path(root, "meta", "episodes").glob("chunk-*/file-*.parquet"))
    out = {}
    for f in files:
        t = pq.read_table(f)
        if "demo_score/strategy" not in t.schema.names:
            return None
        for e, s in zip(
            t.column("episode_index").to_pylist(), t.column("demo_score/strategy").to_pylist()
        ):
            if s is not None:
                out[int(e)] = s
    return out or None


class Attribution:
    """A linear discriminant of the strategies over lifted frames, and the class
    centres of the episodes' mean projections."""

    def __init__(self, episodes, labels):
        names = sorted(set(labels))
        x = np.concatenate(episodes)
        self.mean, self.std = x.mean(0), x.std(0)
        self.std[self.std < 1e-8] = 1.0
        z = (x - self.mean) / self.std
        y = np.concatenate([[labels[i]] * len(e) for i, e in enumerate(episodes)])
        d = z.shape[1]
        within = np.zeros((d, d))
        between = np.zeros((d, d))
        centre = z.mean(0)
        for s in names:
            zs = z[y == s]
            mu = zs.mean(0)
            within += (zs - mu).T @ (zs - mu)
            between += len(zs) * np.outer(mu - centre, mu - centre)
        # Ridge on the within-class scatter: some dims (a quaternion's parts) are
        # nearly constant in one strategy.
        within += 1e-3 * np.trace(within) / d * np.eye(d)
        vals, vecs = np.linalg.eig(np.linalg.solve(within, between))
        order = np.argsort(-vals.real)[: len(names) - 1]
        self.w = vecs[:, order].real
        # The fitted episodes' own embeddings, kept: the demo tables use them.
        self.embedded = np.asarray([self.embed(e) for e in episodes])
        emb = self.embedded
        self.centres = {s: emb[[i for i, l in enumerate(labels) if l == s]].mean(0) for s in names}
        self.own = float(
            np.median([np.linalg.norm(emb[i] - self.centres[l]) for i, l in enumerate(labels)])
        )

    def embed(self, frames):
        return (((frames - self.mean) / self.std) @ self.w).mean(0)

    def nearest(self, frames):
        """(strategy, distance to its centre, embedding), or (None, inf, None)
        for an episode with no lifted frame."""
        if len(frames) == 0:
            return None, np.inf, None
        e = self.embed(frames)
        dist = {s: np.linalg.norm(e - c) for s, c in self.centres.items()}
        best = min(dist, key=dist.get)
        return best, dist[best], e


def measure(run):
    """The attribution of every rollout of a bench run, as a JSON-ready dict."""
    run = Path(run)
    demos, _, labels = read_lerobot(run / "demos")
    if labels is None:
        sys.exit(f"{run / 'demos'}: no strategy labels (only scripted demos carry them)")
    bare = [i for i, e in enumerate(demos) if len(e) == 0]
    if bare:
        sys.exit(f"{run / 'demos'}: episode {bare[0]} never lifts the peg above {LIFTED} m")
    names = sorted(set(labels))
    confusion = {s: {t: 0 for t in names} for s in names}
    for fold in range(FOLDS):
        train = [i for i in range(len(demos)) if i % FOLDS != fold]
        model = Attribution([demos[i] for i in train], [labels[i] for i in train])
        for i in range(fold, len(demos), FOLDS):
            confusion[labels[i]][model.nearest(demos[i])[0]] += 1
    model = Attribution(demos, labels)
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]

    def position(e, a, b):
        axis = model.centres[b] - model.centres[a]
        return float((e - model.centres[a]) @ axis / (axis @ axis))

    demo_emb = model.embedded
    ranges = {}
    for a, b in pairs:
        for s in (a, b):
            t = [position(e, a, b) for e, l in zip(demo_emb, labels) if l == s]
            ranges[f"{a}|{b}|{s}"] = [float(x) for x in np.percentile(t, [5, 95])]
    sets = sorted((run / "rollouts").glob("step_*"))
    if not sets:
        sys.exit(f"{run / 'rollouts'}: no step_* rollout sets")
    rollouts = []
    for step in sets:
        episodes, ok, _ = read_lerobot(step)
        for i, (frames, success) in enumerate(zip(episodes, ok)):
            s, dist, e = model.nearest(frames)
            rollouts.append(
                {
                    "checkpoint": step.name,
                    "episode": i,
                    "success": bool(success),
                    "strategy": s,
                    # Four decimals: the tables bin at 0.25, and the file stays small.
                    "distance": None if s is None else round(float(dist), 4),
                    "positions": {}
                    if e is None
                    else {f"{a}|{b}": round(position(e, a, b), 4) for a, b in pairs},
                }
            )
    return {
        "run": str(run),
        "method": {"lifted_m": LIFTED, "folds": FOLDS, "features": FEATURES},
        "strategies": names,
        "demo_confusion": confusion,
        "demo_distance_median": model.own,
        "centre_distances": {
            f"{a}|{b}": float(np.linalg.norm(model.centres[a] - model.centres[b]))
            for a, b in pairs
        },
        "demo_position_ranges": ranges,
        "rollouts": rollouts,
    }


NEVER = "peg never lifted"
BINS = [(-np.inf, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, np.inf)]


def render(m):
    names = m["strategies"]
    conf = m["demo_confusion"]
    total_demos = sum(sum(row.values()) for row in conf.values())
    right = sum(conf[s][s] for s in names)
    print(f"## {m['run']}\n")
    print(
        f"Attribution checked on the demos: {m['method']['folds']}-fold cross-validated accuracy "
        f"{right / total_demos:.1%} ({right}/{total_demos})."
    )
    wrong = [f"{s} → {t} {n}" for s in names for t, n in conf[s].items() if t != s and n]
    if wrong:
        print(f"Demos attributed to another strategy: {', '.join(wrong)}.")
    print()
    cols = names + [NEVER]
    print("| checkpoint | rollouts ok | " + " | ".join(f"{s}: ok / n" for s in cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    rows = m["rollouts"]
    for step in sorted({r["checkpoint"] for r in rows}) + ["all"]:
        these = [r for r in rows if step in ("all", r["checkpoint"])]
        cells = []
        for s in cols:
            k = [r["success"] for r in these if (r["strategy"] or NEVER) == s]
            cells.append(cell(sum(k), len(k)))
        ok = sum(r["success"] for r in these)
        print(f"| {step} | {ok}/{len(these)} | " + " | ".join(cells) + " |")
    print()
    spread = [r["distance"] for r in rows if r["distance"] is not None]
    if spread:
        print(
            "Median distance to the attributed strategy's centre (discriminant units): "
            f"rollouts {np.median(spread):.2f}, demos {m['demo_distance_median']:.2f}; "
            "between centres: "
            + ", ".join(f"{k.replace('|', '–')} {v:.2f}" for k, v in m["centre_distances"].items())
            + ".\n"
        )
    for key in m["centre_distances"]:
        a, b = key.split("|")
        ranges = ", ".join(
            f"{s} demos {lo:.2f} to {hi:.2f}"
            for s in (a, b)
            for lo, hi in [m["demo_position_ranges"][f"{key}|{s}"]]
        )
        on = [(r["positions"][key], r["success"]) for r in rows if r["strategy"] in (a, b)]
        print(
            f"Rollouts attributed to {a} or {b}, by position from {a} (0) to {b} (1); "
            f"{ranges}:\n"
        )
        print("| position | " + " | ".join(label(lo, hi) for lo, hi in BINS) + " |")
        print("|---|" + "---|" * len(BINS))
        cells = []
        for lo, hi in BINS:
            inside = [ok for t, ok in on if lo <= t < hi]
            cells.append(cell(sum(inside), len(inside)))
        print("| rollouts ok / n | " + " | ".join(cells) + " |\n")


def label(lo, hi):
    if lo == -np.inf:
        return f"< {hi}"
    if hi == np.inf:
        return f"≥ {lo}"
    return f"{lo}–{hi}"


def cell(ok, n):
    return f"{ok} / {n} ({ok / n:.0%})" if n else "0 / 0"


def main():
    args = sys.argv[1:]
    if len(args) >= 2 and args[0] == "--table":
        for f in args[1:]:
            render(json.loads(Path(f).read_text()))
    elif len(args) == 2:
        m = measure(args[0])
        out = Path(args[1])
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(m, separators=(",", ":")) + "\n")
        tmp.replace(out)  # whole or not at all
        render(m)
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
