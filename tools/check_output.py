#!/usr/bin/env python3
"""Check demo-score's outputs with the formats' reference readers.

  check_output.py lerobot PATH   -> JSON: rows, indices, column types (pyarrow)
  check_output.py mask FILE KEY  -> JSON: the filter key's dtype and names (h5py)
  check_output.py act DIR N [CAM,...]
                                 -> JSON: ACT's loader reads (utils.py's get_norm_stats and
                                    EpisodicDataset.__getitem__, numpy for torch), with the
                                    named cameras' images (ACT needs at least one to train)
"""
import glob
import json
import os
import sys


def lerobot(root):
    import pyarrow as pa
    import pyarrow.parquet as pq

    info = json.load(open(os.path.join(root, "meta", "info.json")))
    files = sorted(glob.glob(os.path.join(root, "data", "*", "*.parquet")))
    table = pa.concat_tables([pq.read_table(f) for f in files])
    eps = pq.read_table(sorted(glob.glob(os.path.join(root, "meta", "episodes", "*", "*.parquet")))[0])
    tasks = pq.read_table(os.path.join(root, "meta", "tasks.parquet"))
    idx = table.column("index").to_pylist()
    ep = table.column("episode_index").to_pylist()
    print(json.dumps({
        "rows": table.num_rows,
        "total_frames": info["total_frames"],
        "total_episodes": info["total_episodes"],
        "index_is_arange": idx == list(range(len(idx))),
        "episode_indices": sorted(set(ep)),
        "episode_meta_indices": eps.column("episode_index").to_pylist(),
        "from_index": eps.column("dataset_from_index").to_pylist(),
        "to_index": eps.column("dataset_to_index").to_pylist(),
        "task_index_max": max(table.column("task_index").to_pylist()),
        "num_tasks": tasks.num_rows,
        # As LeRobot reads it: pandas, the task strings as the index.
        "task_lookup": task_lookup(root),
        "types": {f.name: str(f.type) for f in table.schema},
        "row_groups": sum(pq.ParquetFile(f).num_row_groups for f in files),
    }))


def task_lookup(root):
    import pandas as pd

    t = pd.read_parquet(os.path.join(root, "meta", "tasks.parquet"))
    return {str(task): int(row.task_index) for task, row in t.iterrows()}


def mask(path, key):
    import h5py

    with h5py.File(path, "r") as f:
        d = f["mask"][key]
        print(json.dumps({"dtype": d.dtype.str, "names": [x.decode() for x in d[:]]}))


def act(root, num_episodes, camera_names=()):
    """The reads ACT's utils.py makes, in its order, with numpy for torch."""
    import h5py
    import numpy as np

    qpos_all, action_all = [], []
    for i in range(num_episodes):
        with h5py.File(os.path.join(root, f"episode_{i}.hdf5"), "r") as f:
            qpos_all.append(f["/observations/qpos"][()])
            f["/observations/qvel"][()]
            action_all.append(f["/action"][()])
    # get_norm_stats: torch.stack needs every episode to have one length.
    qpos = np.stack(qpos_all)
    action = np.stack(action_all)
    with h5py.File(os.path.join(root, "episode_0.hdf5"), "r") as f:
        is_sim = bool(f.attrs["sim"])
        episode_len = f["/action"].shape[0]
        start_ts = episode_len // 2
        f["/observations/qpos"][start_ts]
        f["/observations/qvel"][start_ts]
        image_dict = {c: f[f"/observations/images/{c}"][start_ts] for c in camera_names}
        rest = f["/action"][start_ts:]
    out = {
        "qpos_stack": list(qpos.shape), "action_stack": list(action.shape),
        "is_sim": is_sim, "actions_after_start": int(rest.shape[0]),
    }
    if camera_names:
        # np.stack over cameras, then 'k h w c -> k c h w' and / 255, as ACT does.
        images = np.stack([image_dict[c] for c in camera_names], axis=0)
        chw = np.einsum("khwc->kchw", images) / 255.0
        out.update({
            "image_dtype": str(images.dtype), "image_shape": list(chw.shape),
            "image_min": float(chw.min()), "image_max": float(chw.max()),
        })
    print(json.dumps(out))


if __name__ == "__main__":
    if sys.argv[1] == "lerobot":
        lerobot(sys.argv[2])
    elif sys.argv[1] == "act":
        act(sys.argv[2], int(sys.argv[3]), sys.argv[4].split(",") if len(sys.argv) > 4 else ())
    else:
        mask(sys.argv[2], sys.argv[3])
