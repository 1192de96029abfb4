"""Open robomimic HDF5 files with robomimic 0.3.0 itself, as its trainers do, and report what it sees.

  .venv-lerobot/bin/python tools/robomimic_check.py FILE[:FILTER_KEY] ...   -> JSON list

Per file, with robomimic's own `SequenceDataset` (`make lerobot-setup` installs robomimic
0.3.0 beside LeRobot): the env metadata its trainers read (`get_env_metadata_from_dataset`),
then the dataset as BC-RNN and IQL read it (sequences of 10, `actions`, `rewards`, `dones`,
`next_obs`), once without a cache and once with `hdf5_cache_mode="low_dim"`, restricted to
`filter_by_attribute=FILTER_KEY` when one is given. Reports the demos it selected, the
samples, every sample's shapes and the sum of the first action of each sample.
Exits 1 naming the file when robomimic refuses it.
"""

import json
import sys


def check(arg: str) -> dict:
    import h5py
    import numpy as np
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    path, _, filter_key = arg.partition(":")
    with h5py.File(path, "r") as f:
        first = sorted(f["data"].keys())[0]
        obs_keys = sorted(f[f"data/{first}/obs"].keys())
    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": obs_keys}})
    env_meta = FileUtils.get_env_metadata_from_dataset(path)
    out = {"path": arg, "env_name": env_meta.get("env_name"), "obs_keys": obs_keys}
    for cache in (None, "low_dim"):
        ds = SequenceDataset(
            hdf5_path=path,
            obs_keys=obs_keys,
            dataset_keys=("actions", "rewards", "dones"),
            seq_length=10,
            pad_seq_length=True,
            hdf5_cache_mode=cache,
            filter_by_attribute=filter_key or None,
            load_next_obs=True,
        )
        shapes, action_sum = set(), 0.0
        for i in range(len(ds)):
            s = ds[i]
            shapes.add(
                json.dumps(
                    {
                        "actions": list(s["actions"].shape),
                        "rewards": list(s["rewards"].shape),
                        "dones": list(s["dones"].shape),
                        "obs": {k: list(v.shape) for k, v in s["obs"].items()},
                        "next_obs": {k: list(v.shape) for k, v in s["next_obs"].items()},
                    },
                    sort_keys=True,
                )
            )
            action_sum += float(np.asarray(s["actions"][0], dtype=np.float64).sum())
        out[str(cache)] = {
            "demos": [str(d) for d in ds.demos],
            "samples": len(ds),
            "shapes": [json.loads(x) for x in sorted(shapes)],
            "first_action_sum": action_sum,
        }
        ds.close_and_delete_hdf5_handle()
    return out


def main() -> int:
    # robomimic prints its progress to stdout: keep stdout for the JSON.
    real_stdout, sys.stdout = sys.stdout, sys.stderr
    out = []
    for arg in sys.argv[1:]:
        try:
            out.append(check(arg))
        except Exception as e:  # noqa: BLE001 - report which file robomimic refused
            print(f"{arg}: robomimic 0.3.0 refused it: {type(e).__name__}: {e}", file=sys.stderr)
            return 1
    print(json.dumps(out), file=real_stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
