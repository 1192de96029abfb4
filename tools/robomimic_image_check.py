"""robomimic 0.3.0 on the camera images demo-score wrote: its image path reads them.

  .venv-lerobot/bin/python tools/robomimic_image_check.py FILE ALOHA_DIR CAMERA  -> JSON

FILE and ALOHA_DIR hold the same episodes, collected twice from the same seed
(`collect --cameras CAMERA --format robomimic` and `--format aloha --ragged`). robomimic's own
`SequenceDataset`, with `CAMERA_image` registered as an `rgb` observation (as its image
configs do) and `next_obs` loaded, returns each sample's frames, which `ObsUtils.process_obs`
turns into what its image encoders read (float (3, H, W) in [0, 1]); every demo's first,
middle and last sample are compared with
the ALOHA folder's raw frames: the largest absolute difference in intensity levels (0 when
robomimic reads our bytes as they were rendered). Exits 1 when robomimic refuses the file.
"""

import json
import sys


def main() -> int:
    real_stdout, sys.stdout = sys.stdout, sys.stderr  # robomimic prints progress
    import h5py
    import numpy as np
    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.utils.dataset import SequenceDataset

    path, aloha_dir, camera = sys.argv[1], sys.argv[2], sys.argv[3]
    key = f"{camera}_image"
    with h5py.File(path, "r") as f:
        demos = sorted(f["data"].keys(), key=lambda d: int(d.split("_")[1]))
        low_dim = sorted(k for k in f[f"data/{demos[0]}/obs"].keys() if k != key)
        lengths = [int(f[f"data/{d}"].attrs["num_samples"]) for d in demos]
    ObsUtils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": low_dim, "rgb": [key]}})
    ds = SequenceDataset(
        hdf5_path=path,
        obs_keys=low_dim + [key],
        dataset_keys=("actions", "rewards", "dones"),
        seq_length=1,
        pad_seq_length=True,
        hdf5_cache_mode=None,
        load_next_obs=True,
    )
    worst, checked, start, shape = 0.0, 0, 0, None
    for e, length in enumerate(lengths):
        with h5py.File(f"{aloha_dir}/episode_{e}.hdf5", "r") as f:
            raw = f[f"observations/images/{camera}"][()]
        for t in sorted({0, length // 2, length - 1}):
            s = ds[start + t]
            shape = list(s["obs"][key].shape)  # as stored: (1, H, W, 3) uint8
            # What a robomimic trainer feeds its image encoder: float (3, H, W) in [0, 1].
            img = ObsUtils.process_obs(s["obs"][key], obs_key=key)[0]
            nxt = ObsUtils.process_obs(s["next_obs"][key], obs_key=key)[0]
            got = img.transpose(1, 2, 0) * 255.0
            want_next = raw[min(t + 1, length - 1)].astype(np.float64)
            worst = max(
                worst,
                float(np.abs(got - raw[t]).max()),
                float(np.abs(nxt.transpose(1, 2, 0) * 255.0 - want_next).max()),
            )
            checked += 1
        start += length
    ds.close_and_delete_hdf5_handle()
    print(
        json.dumps(
            {
                "samples_checked": checked,
                "stored_shape": shape,
                "processed_shape": list(img.shape),
                "max_abs_error_levels": worst,
            }
        ),
        file=real_stdout,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
