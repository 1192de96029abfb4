#!/usr/bin/env python3
"""How many rollouts per checkpoint does curation need? On a finished ALOHA
evidence run, curate again on seeded subsamples of k rollouts per checkpoint
(every checkpoint, the held-out one included), k in K, with the run's own
seed and options (the Python package runs the same curation as the CLI; the
k = all row must reproduce the run's own keep set), and record per curation
the verdict, skill, held-out AUROC with its interval and the keep rate of
every strategy. Writes one JSON line per (k, subsample seed) to OUT and
renders nothing; `--table` prints the Markdown table from OUT.

Usage: rollouts_needed_sweep.py RUN OUT [--k 10,25,50,100] [--draws 3]
       rollouts_needed_sweep.py --table OUT [OUT ...]
"""
import argparse
import glob
import json
import os
import sys

import numpy as np


def read_rollouts(step_dir, key="observation.state", with_success=True):
    """A LeRobot dataset's episodes (frames x dims) and success labels."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted(glob.glob(os.path.join(step_dir, "data", "*", "*.parquet")))
    cols = [key, "episode_index"] + (["next.success"] if with_success else [])
    table = pa.concat_tables([pq.read_table(f, columns=cols) for f in files])
    ep = table.column("episode_index").to_numpy()
    x = np.stack(table.column(key).to_numpy(zero_copy_only=False)).astype(np.float32)
    s = (np.array(table.column("next.success").to_pylist()).reshape(len(ep), -1)[:, 0]
         if with_success else np.zeros(len(ep)))
    episodes, labels = [], []
    for e in np.unique(ep):
        rows = ep == e
        episodes.append(x[rows])
        labels.append(float(s[rows].any()))
    return episodes, labels


def sweep(run, out, ks, draws):
    import demo_score

    summary = json.load(open(os.path.join(run, "curate", "demo-score", "scores.json")))["summary"]
    seed = summary["seed"]
    # Demos in memory too (the package takes labels only with arrays), in
    # episode order, with the strategy labels the run's curation recorded.
    demos, _ = read_rollouts(os.path.join(run, "demos"), with_success=False)
    recorded = json.load(open(os.path.join(run, "curate", "demo-score", "scores.json")))["demos"]
    strategies = [d["strategy"] for d in sorted(recorded, key=lambda d: d["episode_index"])]
    steps = sorted(glob.glob(os.path.join(run, "rollouts", "step_*")))
    sets = [read_rollouts(s) for s in steps]
    done = set()
    if os.path.exists(out):
        done = {(r["k"], r["draw"]) for r in map(json.loads, open(out))}
    for k in ks:
        for draw in range(draws if k < len(sets[0][0]) else 1):
            if (k, draw) in done:
                continue
            rng = np.random.default_rng(1000 * seed + 17 * k + draw)
            rollouts, success = [], []
            for eps, labels in sets:
                pick = sorted(rng.choice(len(eps), size=min(k, len(eps)), replace=False))
                rollouts.append([eps[i] for i in pick])
                success.append([labels[i] for i in pick])
            try:
                c = demo_score.curate(
                    demos, rollouts, success=success, demo_strategies=strategies,
                    fps=50.0, seed=seed, dry_run=True, progress=False,
                )
            except demo_score.BadInputError as e:
                # A subsample can leave a checkpoint with one outcome: curate
                # refuses it, and that is the draw's result.
                row = {"run": run, "k": k, "draw": draw, "seed": seed,
                       "successes": [int(sum(x)) for x in success], "refused": str(e)}
                with open(out, "a") as f:
                    f.write(json.dumps(row) + "\n")
                print(json.dumps(row), flush=True)
                continue
            s = c.summary
            row = {
                "run": run, "k": k, "draw": draw, "seed": seed,
                "successes": [int(sum(x)) for x in success],
                "verdict": s["signal"]["verdict"], "skill": s["signal"]["skill"],
                "auroc": s["signal"]["auroc"], "auroc_ci90": s["signal"]["auroc_ci90"],
                "demos_kept": s["demos_kept"],
                "kept_per_strategy": {n: v["kept"] for n, v in s["demos_per_strategy"].items()},
            }
            with open(out, "a") as f:
                f.write(json.dumps(row) + "\n")
            print(json.dumps(row), flush=True)


def table(paths):
    print("| run | rollouts per checkpoint | draw | successes per checkpoint | verdict | skill | AUROC [90%] | demos kept per strategy (of the mixture's counts) |")
    print("|---|---|---|---|---|---|---|---|")
    for p in paths:
        for r in sorted(map(json.loads, open(p)), key=lambda r: (r["k"], r["draw"])):
            run = "/".join(r["run"].rstrip("/").split("/")[-2:])
            if "refused" in r:
                print(f"| {run} | {r['k']} | {r['draw']} | {', '.join(map(str, r['successes']))} | "
                      f"refused: a checkpoint with one outcome | | | |")
                continue
            lo, hi = r["auroc_ci90"]
            kept = ", ".join(f"{n} {v}" for n, v in sorted(r["kept_per_strategy"].items()))
            print(f"| {run} | {r['k']} | {r['draw']} | {', '.join(map(str, r['successes']))} | "
                  f"{r['verdict']} | {r['skill']:.3f} | {r['auroc']:.3f} [{lo:.3f}, {hi:.3f}] | {kept} |")


if __name__ == "__main__":
    if sys.argv[1] == "--table":
        table(sys.argv[2:])
        sys.exit(0)
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("out")
    ap.add_argument("--k", default="10,25,50,100")
    ap.add_argument("--draws", type=int, default=3)
    a = ap.parse_args()
    sweep(a.run, a.out, [int(k) for k in a.k.split(",")], a.draws)
