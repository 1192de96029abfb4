#!/usr/bin/env python3
"""Could curate tell, without strategy labels, which demos the rollouts never follow?

`tools/rollout_strategies.py` answers it with the labels. This asks whether a
label-free measure would: a discriminant of demo frames against rollout frames
(Fisher's, on the standardised features and their squares, fitted on 4/5 of
the demos and of the rollouts, applied to the held-out fifth of the demos). A
demo's score is the median of its frames' projections, in units of the
rollouts' own spread, from the rollouts' mean: how far its states lie on the
side the rollouts do not go. The unvisited strategy should score highest.

It is run on three choices of frames and features, because that is what a
label-free flag in curate would have to fix in advance:
  state/all     the robot state, every frame (curate's own features on ALOHA)
  objects/all   robot state and object poses, every frame
  objects/lift  robot state and object poses, the frames after the peg is lifted
Per strategy it prints the demos' median score (10-90% range) and the AUROC of
the score for telling that strategy's demos from all others (0.5: blind).

Usage: tools/visit_discriminant.py RUN_DIR OUT.json
       tools/visit_discriminant.py --table OUT.json [OUT.json ...]
The first form measures one bench run (its `demos/` and `rollouts/step_*/`, LeRobot
v3: the rollouts are not tracked, so keep OUT.json) and prints its rows; the second
prints the Markdown table from such files. Needs numpy and pyarrow (.venv has both).
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import rollout_strategies as rs  # noqa: E402

ROBOT_DIMS = 14  # observation.state: the joints, before the object poses
# (name, leading feature columns kept, only the frames after the lift?)
SETTINGS = [
    ("state/all", ROBOT_DIMS, False),
    ("objects/all", None, False),
    ("objects/lift", None, True),
]
FOLDS = 5


def select(frames, dims, lifted):
    """One setting's view of every frame of every episode (read once)."""
    out = []
    for e in frames:
        if lifted:
            e = e[e[:, rs.PEG_Z] > rs.LIFTED]
        out.append(e[:, :dims])
    return out


def auroc(pos, neg):
    pos, neg = np.asarray(pos), np.asarray(neg)
    return float(((pos[:, None] > neg[None, :]).mean() + 0.5 * (pos[:, None] == neg[None, :]).mean()))


def scores(demos, rollouts, seed=0):
    x = np.concatenate(demos)
    mu, sd = x.mean(0), x.std(0) + 1e-6

    def f(e):
        z = (e - mu) / sd
        return np.concatenate([z, z**2], 1)

    rng = np.random.default_rng(seed)
    fd = rng.permutation(len(demos)) % FOLDS
    fr = rng.permutation(len(rollouts)) % FOLDS
    out = np.zeros(len(demos))
    for k in range(FOLDS):
        a = np.concatenate([f(demos[i]) for i in range(len(demos)) if fd[i] != k])
        b = np.concatenate([f(rollouts[i]) for i in range(len(rollouts)) if fr[i] != k])
        sw = (np.cov(a.T) * len(a) + np.cov(b.T) * len(b)) / (len(a) + len(b))
        w = np.linalg.solve(sw + 1e-3 * np.eye(len(sw)), a.mean(0) - b.mean(0))
        pb = b @ w
        for i in np.flatnonzero(fd == k):
            out[i] = np.median((f(demos[i]) @ w - pb.mean()) / pb.std())
    return out


HEADER = (
    "| run | frames | strategy | demos | score, median [10–90%] | AUROC vs the rest |\n"
    "|---|---|---|---|---|---|"
)


def row(r):
    return (
        f"| {r['run']} | {r['frames']} | `{r['strategy']}` | {r['demos']} | "
        f"{r['median']:.2f} [{r['q10']:.2f}, {r['q90']:.2f}] | {r['auroc']:.2f} |"
    )


def measure(run):
    run = Path(run)
    steps = sorted((run / "rollouts").glob("step_*"))
    if not steps:
        sys.exit(f"{run}: no rollouts/step_* (a bench run whose rollouts are still on disk?)")
    all_demos, _, strategy = rs.read_lerobot(run / "demos", lifted=None)
    if strategy is None:
        sys.exit(f"{run}/demos: no demo_score/strategy labels (scripted demos needed)")
    all_rollouts = [e for s in steps for e in rs.read_lerobot(s, lifted=None)[0]]
    rows = []
    for name, dims, lifted in SETTINGS:
        demos = select(all_demos, dims, lifted)
        rollouts = [e for e in select(all_rollouts, dims, lifted) if len(e)]
        keep = [i for i, e in enumerate(demos) if len(e)]
        sc = scores([demos[i] for i in keep], rollouts)
        st = np.array([strategy[i] for i in keep])
        for s in sorted(set(st)):
            v = sc[st == s]
            q = np.quantile(v, [0.1, 0.5, 0.9])
            rows.append(
                {
                    "run": f"{run.parent.name} {run.name}",
                    "frames": name,
                    "strategy": str(s),
                    "demos": int(len(v)),
                    "median": float(q[1]),
                    "q10": float(q[0]),
                    "q90": float(q[2]),
                    "auroc": auroc(v, sc[st != s]),
                }
            )
    return rows


def main(args):
    if len(args) >= 2 and args[0] == "--table":
        print(HEADER)
        for f in args[1:]:
            for r in json.loads(Path(f).read_text())["rows"]:
                print(row(r))
        return
    if len(args) != 2 or args[0].startswith("-"):
        sys.exit(__doc__)
    rows = measure(args[0])
    out = Path(args[1])
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps({"run": str(args[0]), "rows": rows}, indent=1) + "\n")
    tmp.replace(out)
    print(HEADER)
    for r in rows:
        print(row(r))


if __name__ == "__main__":
    main(sys.argv[1:])
