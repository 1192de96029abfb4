#!/usr/bin/env python3
"""Write the small test fixtures with the formats' reference writers.

LeRobot trees are written with pyarrow the way `lerobot` writes them (v3.0: one
row group per episode, FixedSizeList vectors, meta/episodes + tasks.parquet +
stats.json; v2.1: one parquet per episode and jsonl metadata). robomimic and
ACT/ALOHA files are written with h5py exactly as their own scripts do.

Usage: python tools/make_fixtures.py crates/data/tests/fixtures
The output is committed; rerun only to change the fixtures.
"""
import json
import os
import shutil
import sys

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

RNG = np.random.default_rng(7)
FPS = 10
LENGTHS = [5, 7, 6]
TASKS = ["insert the peg", "push the block"]


def stats(a):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    return {
        "min": a.min(0).tolist(),
        "max": a.max(0).tolist(),
        "mean": a.mean(0).tolist(),
        "std": a.std(0).tolist(),
        "count": [int(a.shape[0])],
    }


def episode_columns(ep, start, n):
    state = RNG.normal(size=(n, 4)).astype(np.float32)
    action = RNG.normal(size=(n, 3)).astype(np.float32)
    reward = np.linspace(0, ep + 1, n).astype(np.float32)
    success = np.zeros(n, dtype=bool)
    if ep != 1:
        success[-1] = True
    return {
        "observation.state": state,
        "action": action,
        "next.reward": reward,
        "next.success": success,
        "timestamp": (np.arange(n) / FPS).astype(np.float32),
        "frame_index": np.arange(n, dtype=np.int64),
        "episode_index": np.full(n, ep, dtype=np.int64),
        "index": np.arange(start, start + n, dtype=np.int64),
        "task_index": np.full(n, ep % 2, dtype=np.int64),
    }


def to_table(cols, fixed=True):
    arrays, names = [], []
    for k, v in cols.items():
        if v.ndim == 2:
            flat = pa.array(v.reshape(-1), type=pa.float32())
            if fixed:
                arr = pa.FixedSizeListArray.from_arrays(flat, v.shape[1])
            else:
                offsets = pa.array(np.arange(0, v.size + 1, v.shape[1], dtype=np.int32))
                arr = pa.ListArray.from_arrays(offsets, flat)
        else:
            arr = pa.array(v)
        arrays.append(arr)
        names.append(k)
    return pa.Table.from_arrays(arrays, names=names)


def features(video=True):
    f = {
        "observation.state": {"dtype": "float32", "shape": [4], "names": ["x", "y", "z", "w"]},
        "action": {"dtype": "float32", "shape": [3], "names": {"motors": ["m0", "m1", "m2"]}},
        "next.reward": {"dtype": "float32", "shape": [1], "names": None},
        "next.success": {"dtype": "bool", "shape": [1], "names": None},
    }
    if video:
        f["observation.images.top"] = {
            "dtype": "video",
            "shape": [4, 6, 3],
            "names": ["height", "width", "channels"],
            "info": {"video.fps": FPS, "video.codec": "av1"},
        }
    for k, dt in [("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                  ("index", "int64"), ("task_index", "int64")]:
        f[k] = {"dtype": dt, "shape": [1], "names": None}
    return f


HF_META = json.dumps({"info": {"features": {"note": "written by demo-score's fixture script"}}})


def ragged_state(n):
    """observation.state as list<float> with one 3-value row among 4-value rows."""
    lens = [4] * n
    lens[2] = 3
    offsets = np.concatenate([[0], np.cumsum(lens)]).astype(np.int32)
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(RNG.normal(size=offsets[-1]).astype(np.float32)))


def write_v3(root, fixed=True, video=True, nan=False, ragged=False):
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(f"{root}/data/chunk-000")
    os.makedirs(f"{root}/meta/episodes/chunk-000")
    start = 0
    writer = None
    ep_rows = []
    all_stats = {}
    all_cols = {}
    for ep, n in enumerate(LENGTHS):
        cols = episode_columns(ep, start, n)
        if nan and ep == 2:
            cols["observation.state"][3, 1] = np.nan
        table = to_table(cols, fixed)
        if ragged and ep == 1:
            table = table.set_column(0, "observation.state", ragged_state(n))
        table = table.replace_schema_metadata({"huggingface": HF_META})
        if writer is None:
            writer = pq.ParquetWriter(f"{root}/data/chunk-000/file-000.parquet", table.schema,
                                      compression="snappy", store_schema=fixed)
        writer.write_table(table, row_group_size=n)
        row = {
            "episode_index": ep,
            "tasks": [TASKS[ep % 2]],
            "length": n,
            "data/chunk_index": 0,
            "data/file_index": 0,
            "dataset_from_index": start,
            "dataset_to_index": start + n,
        }
        if video:
            row["videos/observation.images.top/chunk_index"] = 0
            row["videos/observation.images.top/file_index"] = 0
            row["videos/observation.images.top/from_timestamp"] = start / FPS
            row["videos/observation.images.top/to_timestamp"] = (start + n) / FPS
        for k, v in cols.items():
            all_cols.setdefault(k, []).append(v.astype(np.float64))
            s = stats(v)
            all_stats.setdefault(k, []).append(s)
            for name, val in s.items():
                row[f"stats/{k}/{name}"] = val
        if video:
            for name, val in {"min": [[[0.0]]] * 3, "max": [[[1.0]]] * 3, "mean": [[[0.5]]] * 3,
                              "std": [[[0.2]]] * 3, "count": [n]}.items():
                row[f"stats/observation.images.top/{name}"] = val
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        ep_rows.append(row)
        start += n
    writer.close()
    pq.write_table(pa.Table.from_pylist(ep_rows), f"{root}/meta/episodes/chunk-000/file-000.parquet")
    pq.write_table(pa.table({"task_index": pa.array([0, 1], type=pa.int64()), "task": TASKS}),
                   f"{root}/meta/tasks.parquet")
    # Aggregate as lerobot does: concatenating frames gives the same min/max/mean/std.
    agg = {k: stats(np.concatenate(v)) for k, v in all_cols.items()}
    if video:
        agg["observation.images.top"] = {"min": [[[0.0]]] * 3, "max": [[[1.0]]] * 3,
                                         "mean": [[[0.5]]] * 3, "std": [[[0.2]]] * 3, "count": [sum(LENGTHS)]}
        os.makedirs(f"{root}/videos/observation.images.top/chunk-000")
        with open(f"{root}/videos/observation.images.top/chunk-000/file-000.mp4", "wb") as fh:
            fh.write(b"\x00\x00\x00\x18ftypmp42 not a real video, only bytes to carry")
    json.dump(agg, open(f"{root}/meta/stats.json", "w"), indent=2)
    info = {
        "codebase_version": "v3.0",
        "robot_type": "aloha",
        "total_episodes": len(LENGTHS),
        "total_frames": sum(LENGTHS),
        "total_tasks": len(TASKS),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": FPS,
        "splits": {"train": f"0:{len(LENGTHS)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" if video else None,
        "features": features(video),
    }
    json.dump(info, open(f"{root}/meta/info.json", "w"), indent=4)


def write_v21(root):
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(f"{root}/data/chunk-000")
    os.makedirs(f"{root}/meta")
    start = 0
    eps, ep_stats = [], []
    for ep, n in enumerate(LENGTHS):
        cols = episode_columns(ep, start, n)
        pq.write_table(to_table(cols), f"{root}/data/chunk-000/episode_{ep:06d}.parquet")
        eps.append({"episode_index": ep, "tasks": [TASKS[ep % 2]], "length": n})
        ep_stats.append({"episode_index": ep, "stats": {k: stats(v) for k, v in cols.items()}})
        start += n
    with open(f"{root}/meta/episodes.jsonl", "w") as f:
        f.writelines(json.dumps(e) + "\n" for e in eps)
    with open(f"{root}/meta/episodes_stats.jsonl", "w") as f:
        f.writelines(json.dumps(e) + "\n" for e in ep_stats)
    with open(f"{root}/meta/tasks.jsonl", "w") as f:
        f.writelines(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(TASKS))
    info = {
        "codebase_version": "v2.1",
        "robot_type": None,
        "total_episodes": len(LENGTHS),
        "total_frames": sum(LENGTHS),
        "total_tasks": len(TASKS),
        "total_videos": 0,
        "total_chunks": 1,
        "chunks_size": 1000,
        "fps": FPS,
        "splits": {"train": f"0:{len(LENGTHS)}"},
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": None,
        "features": features(video=False),
    }
    json.dump(info, open(f"{root}/meta/info.json", "w"), indent=4)


def write_robomimic(path, drop_actions=False, empty=False):
    if os.path.exists(path):
        os.remove(path)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        names = []
        for i, n in enumerate([] if empty else LENGTHS):
            g = data.create_group(f"demo_{i}")
            if not (drop_actions and i == 1):
                g.create_dataset("actions", data=RNG.uniform(-1, 1, size=(n, 2)))
            g.create_dataset("rewards", data=np.linspace(0, 1, n))
            g.create_dataset("dones", data=np.eye(1, n, n - 1, dtype=np.int64)[0])
            g.create_dataset("states", data=RNG.normal(size=(n, 6)))
            g.create_dataset("obs/robot0_eef_pos", data=RNG.normal(size=(n, 3)), compression="gzip")
            g.create_dataset("obs/object", data=RNG.normal(size=(n, 5)).astype(np.float32))
            g.create_dataset("obs/agentview_image", data=RNG.integers(0, 255, size=(n, 4, 4, 3), dtype=np.uint8))
            g.attrs["num_samples"] = n
            if i == 2:
                g.attrs["success"] = True
            total += n
            names.append(f"demo_{i}")
        data.attrs["total"] = total
        data.attrs["env_args"] = json.dumps({"env_name": "Square", "type": 1, "env_kwargs": {}})
        if names:
            f.create_dataset("mask/train", data=np.array(names[:2], dtype="S"))
            f.create_dataset("mask/valid", data=np.array(names[2:], dtype="S"))


def write_aloha(root):
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(root)
    for i, n in enumerate(LENGTHS):
        with h5py.File(f"{root}/episode_{i}.hdf5", "w") as f:
            f.attrs["sim"] = True
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=RNG.normal(size=(n, 14)).astype(np.float32))
            obs.create_dataset("qvel", data=RNG.normal(size=(n, 14)).astype(np.float32))
            img = obs.create_group("images")
            img.create_dataset("top", data=RNG.integers(0, 255, size=(n, 4, 6, 3), dtype=np.uint8),
                               chunks=(1, 4, 6, 3))
            f.create_dataset("action", data=RNG.normal(size=(n, 14)).astype(np.float32))


def main(out):
    os.makedirs(out, exist_ok=True)
    write_v3(f"{out}/lerobot_v3")
    write_v3(f"{out}/lerobot_v3_noschema", fixed=False, video=False)
    write_v3(f"{out}/lerobot_v3_nan", video=False, nan=True)
    write_v3(f"{out}/lerobot_v3_ragged", fixed=False, video=False, ragged=True)
    write_v21(f"{out}/lerobot_v21")
    write_robomimic(f"{out}/robomimic.hdf5")
    write_robomimic(f"{out}/robomimic_no_actions.hdf5", drop_actions=True)
    write_robomimic(f"{out}/robomimic_empty.hdf5", empty=True)
    write_aloha(f"{out}/aloha")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "crates/data/tests/fixtures")
