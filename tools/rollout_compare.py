#!/usr/bin/env python3
"""Compare rollout datasets (LeRobot) episode by episode: the same seeds rolled
out twice (another CPU code path, another worker count) give the same actions,
the same lengths and the same successes, or show where they part.

Usage: tools/rollout_compare.py REFERENCE OTHER [OTHER ...]
Prints, per OTHER: successes of each, episodes whose success flipped, episodes
whose length differs, and the largest action difference over the frames both
episodes have (0 means bit-identical actions).
"""
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq


def episodes(root):
    """episode_index -> (success, length, actions [frames x dims])."""
    files = sorted(Path(root, "data").glob("chunk-*/file-*.parquet"))
    if not files:
        sys.exit(f"{root}: no data/chunk-*/file-*.parquet (a LeRobot v3 dataset?)")
    frames = []
    for f in files:
        t = pq.read_table(f, columns=["episode_index", "action", "next.success"])
        frames.append(t.to_pydict())
    out = {}
    for d in frames:
        for ep, act, ok in zip(d["episode_index"], d["action"], d["next.success"]):
            e = out.setdefault(ep, [False, 0, []])
            e[0] = e[0] or bool(ok)
            e[1] += 1
            e[2].append(act)
    return {k: (v[0], v[1], np.asarray(v[2], dtype=np.float64)) for k, v in out.items()}


def compare(a, b, other):
    """Episodes `a` (the reference) against `b`, read from `other`."""
    if a.keys() != b.keys():
        sys.exit(f"{other}: other episodes than the reference")
    flipped = longer = 0
    diff = 0.0
    first = []  # per episode whose actions differ: the first frame that does
    for k, (ok_a, len_a, act_a) in a.items():
        ok_b, len_b, act_b = b[k]
        flipped += ok_a != ok_b
        longer += len_a != len_b
        n = min(len_a, len_b)  # the frames both episodes have
        differs = np.any(act_a[:n] != act_b[:n], axis=1)
        if differs.any():
            first.append(int(np.argmax(differs)))
            diff = max(diff, float(np.abs(act_a[:n] - act_b[:n]).max()))
    return {
        "successes": (sum(v[0] for v in a.values()), sum(v[0] for v in b.values())),
        "episodes": len(a),
        "success_flipped": flipped,
        "length_differs": longer,
        "actions_differ": len(first),
        "first_differing_frame_median": float(np.median(first)) if first else None,
        "max_action_diff": diff,
    }


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    reference = episodes(sys.argv[1])
    for other in sys.argv[2:]:
        print(f"{other}: {compare(reference, episodes(other), other)}")
