"""LeRobot on a camera dataset demo-score wrote: it decodes our frames, and trains on them.

  .venv-lerobot/bin/python tools/lerobot_camera_check.py LEROBOT_DIR ALOHA_DIR CAMERA WORK_DIR  -> JSON

LEROBOT_DIR and ALOHA_DIR hold the same episodes, collected twice from the same seed
(`collect --cameras CAMERA --format lerobot` and `--format aloha --ragged`): ALOHA keeps the
rendered frames raw (`observations/images/CAMERA`, uint8), LeRobot as AV1 video. With lerobot
0.4.4's own classes:
- `LeRobotDataset` decodes frames (its default video backend) at the first, middle and last
  frame of every episode; each is compared with the raw frame: mean and largest absolute error
  in intensity levels (0-255);
- `meta.stats` has the camera's per-channel statistics, shape (3, 1, 1);
- `lerobot-train` runs ACT and Diffusion Policy for 2 steps each on CPU (ACT's backbone from
  scratch: its ImageNet weights cannot be downloaded here), saves a checkpoint, and the saved
  config lists the camera among the policy's visual inputs.

Exits 1 naming the step that failed.
"""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def decoded_vs_raw(lerobot_dir: Path, aloha_dir: Path, camera: str) -> dict:
    import h5py
    import numpy as np
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    key = f"observation.images.{camera}"
    ds = LeRobotDataset(f"local/{lerobot_dir.name}", root=lerobot_dir)
    errors, worst, checked = [], 0.0, 0
    start = 0
    for e in range(ds.meta.total_episodes):
        length = int(ds.meta.episodes[e]["length"])
        with h5py.File(aloha_dir / f"episode_{e}.hdf5", "r") as f:
            raw = f[f"observations/images/{camera}"]
            if raw.shape[0] != length:
                raise SystemExit(f"episode {e}: {raw.shape[0]} raw frames, {length} in LeRobot")
            for t in sorted({0, length // 2, length - 1}):
                item = ds[start + t]
                img = item[key]  # (C, H, W) float in [0, 1]
                got = (img.permute(1, 2, 0).numpy() * 255.0).astype(np.float64)
                want = raw[t].astype(np.float64)
                if got.shape != want.shape:
                    raise SystemExit(f"episode {e} frame {t}: shape {got.shape} vs {want.shape}")
                d = np.abs(got - want)
                errors.append(float(d.mean()))
                worst = max(worst, float(np.percentile(d, 99)))
                checked += 1
        start += length
    stats = ds.meta.stats[key]
    return {
        "frames_checked": checked,
        "mean_abs_error_levels": float(sum(errors) / len(errors)),
        "worst_frame_mean_abs_error_levels": float(max(errors)),
        "p99_abs_error_levels": worst,
        "stats_shape": list(np.asarray(stats["mean"]).shape),
        "stats_mean": np.asarray(stats["mean"]).reshape(-1).tolist(),
    }


def train(lerobot_dir: Path, camera: str, policy: str, work: Path) -> dict:
    out = work / f"train-{policy}"
    args = [
        str(Path(sys.executable).parent / "lerobot-train"),
        f"--dataset.repo_id=local/{lerobot_dir.name}",
        f"--dataset.root={lerobot_dir}",
        f"--policy.type={policy}",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--steps=2",
        "--batch_size=2",
        "--num_workers=0",
        "--log_freq=1",
        "--eval_freq=0",
        "--save_checkpoint=true",
        "--save_freq=2",
        f"--output_dir={out}",
        "--wandb.enable=false",
    ]
    if policy == "act":
        args.append("--policy.pretrained_backbone_weights=null")
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"lerobot-train {policy} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    cfgs = list(out.glob("checkpoints/*/pretrained_model/config.json"))
    if not cfgs:
        raise SystemExit(f"lerobot-train {policy}: no checkpoint config under {out}")
    cfg = json.loads(cfgs[0].read_text())
    visual = [k for k, f in cfg["input_features"].items() if f["type"] == "VISUAL"]
    losses = [
        float(part.split(":")[1])
        for line in (r.stdout + r.stderr).splitlines()
        if " step:" in line
        for part in line.split()
        if part.startswith("loss:")
    ]
    return {"visual_inputs": visual, "losses": losses}


def main() -> None:
    lerobot_dir, aloha_dir, camera, work = (
        Path(sys.argv[1]),
        Path(sys.argv[2]),
        sys.argv[3],
        Path(sys.argv[4]),
    )
    os.environ.setdefault("HF_LEROBOT_HOME", tempfile.mkdtemp())
    os.environ["HF_HUB_OFFLINE"] = "1"
    report = {"decode": decoded_vs_raw(lerobot_dir, aloha_dir, camera)}
    for policy in ("act", "diffusion"):
        report[policy] = train(lerobot_dir, camera, policy, work)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
