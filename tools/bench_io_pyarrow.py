#!/usr/bin/env python3
"""Reference for `demo-score perf io`: the same work with pyarrow + numpy.

read: load every data parquet and turn each vector feature into a float32
numpy matrix (frames x dims), grouped by episode (what a curation tool needs).
filter-and-write: keep every other episode, renumber episode_index/index,
write one row group per episode. Prints JSON timings.
"""
import glob
import json
import os
import sys
import time

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq


def main(src, out):
    info = json.load(open(os.path.join(src, "meta", "info.json")))
    vec = [k for k, f in info["features"].items() if f["dtype"] == "float32" and f["shape"][0] > 1]
    t0 = time.perf_counter()
    files = sorted(glob.glob(os.path.join(src, "data", "*", "*.parquet")))
    table = pa.concat_tables([pq.read_table(f) for f in files])
    ep = table.column("episode_index").to_numpy()
    bounds = np.flatnonzero(np.diff(ep)) + 1
    episodes = {}
    for k in vec:
        col = table.column(k).combine_chunks()
        m = col.values.to_numpy().reshape(len(col), -1)
        episodes[k] = np.split(m, bounds)
    read_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    keep = np.arange(0, info["total_episodes"], 2)
    mask = pc.is_in(table.column("episode_index"), value_set=pa.array(keep))
    sub = table.filter(mask)
    old_ep = sub.column("episode_index").to_numpy()
    remap = np.full(info["total_episodes"], -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    sub = sub.set_column(sub.schema.get_field_index("episode_index"), "episode_index", pa.array(remap[old_ep]))
    sub = sub.set_column(sub.schema.get_field_index("index"), "index", pa.array(np.arange(len(sub), dtype=np.int64)))
    os.makedirs(os.path.join(out, "data", "chunk-000"), exist_ok=True)
    new_ep = remap[old_ep]
    starts = np.concatenate([[0], np.flatnonzero(np.diff(new_ep)) + 1, [len(sub)]])
    with pq.ParquetWriter(os.path.join(out, "data", "chunk-000", "file-000.parquet"), sub.schema, compression="snappy") as w:
        for a, b in zip(starts[:-1], starts[1:]):
            w.write_table(sub.slice(a, b - a))
    filter_write_s = time.perf_counter() - t0
    print(json.dumps({"read_s": read_s, "filter_write_s": filter_write_s, "episodes_read": len(episodes[vec[0]])}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
