"""Open LeRobot datasets with LeRobot itself, as a trainer does, and report what it sees.

  .venv-lerobot/bin/python tools/lerobot_check.py DATASET ... [--lint DATASET ...]   -> JSON list

Per dataset, with lerobot 0.4.4's own classes (`make lerobot-setup` installs it):
- `LeRobotDatasetMetadata`: totals, fps, the task table (LeRobot keys it by the task string:
  `get_task_index` must find every task), the stats' quantiles (q01..q99, which quantile
  normalisation reads);
- `LeRobotDataset` with `delta_timestamps` as Diffusion Policy trains (2 observation frames,
  16 action frames), iterated whole through a torch DataLoader: every frame's `task` string,
  episode index and chunk shapes, and the sums a caller compares with its own reading;
- the two LeRobot dataset linters: `lelint check` (lerobot-lint 0.1.1), whose format findings
  (timestamps, frame drops, fps, task strings, video lengths) are reported apart from its
  kinematic ones (jitter, joints that never move: what the data is, not how it is written),
  and `lerobot-doctor` (0.2.0), whose per-check severities are reported: for the datasets
  after `--lint` (each linter starts LeRobot afresh, several seconds a dataset).

Exits 1 naming the dataset when LeRobot refuses one. Nothing is written into the datasets
(LeRobot may cache under HF_LEROBOT_HOME, which this script points at a temporary folder).
"""

import json
import os
import sys
import tempfile
from pathlib import Path

OBS_FRAMES = 2
ACTION_FRAMES = 16


def check(root: Path) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    import torch

    repo_id = f"local/{root.name}"
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    fps = meta.fps
    numeric = {k: f for k, f in meta.features.items() if f["dtype"] in ("float32", "float64")}
    state = [k for k in numeric if k.startswith("observation.")]
    delta = {"action": [i / fps for i in range(ACTION_FRAMES)]}
    for k in state:
        delta[k] = [(i - OBS_FRAMES + 1) / fps for i in range(OBS_FRAMES)]
    ds = LeRobotDataset(repo_id, root=root, delta_timestamps=delta)

    tasks = list(meta.tasks.index)
    loader = torch.utils.data.DataLoader(ds, batch_size=64, shuffle=False, num_workers=0)
    frames, action_sum, first_action, task_strings = 0, 0.0, None, set()
    episode_frames: dict[int, int] = {}
    chunk_shapes = {}
    for batch in loader:
        n = batch["action"].shape[0]
        if first_action is None:
            first_action = batch["action"][0, 0].tolist()
        frames += n
        # Frame t's chunk starts at t: its first action is the frame's own.
        action_sum += float(batch["action"][:, 0].double().sum())
        task_strings.update(batch["task"])
        for e in batch["episode_index"].tolist():
            episode_frames[e] = episode_frames.get(e, 0) + 1
        for k in delta:
            chunk_shapes[k] = list(batch[k].shape[1:])
    stats = meta.stats or {}
    return {
        "path": str(root),
        "codebase_version": meta.info.get("codebase_version"),
        "total_episodes": meta.total_episodes,
        "total_frames": meta.total_frames,
        "num_episodes": ds.num_episodes,
        "num_frames": ds.num_frames,
        "fps": fps,
        "tasks": tasks,
        "task_indices": {t: meta.get_task_index(t) for t in tasks},
        "frame_tasks": sorted(task_strings),
        "frames_iterated": frames,
        "episode_lengths": [episode_frames[e] for e in sorted(episode_frames)],
        "action_sum": action_sum,
        "first_action": first_action,
        "chunk_shapes": chunk_shapes,
        "quantiles": {k: sorted(q for q in v if q.startswith("q")) for k, v in stats.items() if k in numeric},
    }


# lerobot-lint's checks of how a dataset is written, not of the motion in it.
LINT_FORMAT_CHECKS = {"TIMESTAMP_NON_MONOTONIC", "FRAME_DROPS", "FPS_MISMATCH", "MISSING_TASK", "VIDEO_LENGTH_MISMATCH"}


def lint(root: Path) -> dict:
    import subprocess

    bin_dir = Path(sys.executable).parent
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "lint.json"
        subprocess.run(
            [bin_dir / "lelint", "check", str(root), "--no-video", "--json", str(report)],
            capture_output=True,
            check=False,
        )
        findings = json.loads(report.read_text())["findings"]
        doctor = subprocess.run(
            [bin_dir / "lerobot-doctor", str(root), "--json"], capture_output=True, text=True, check=False
        )
    checks = json.loads(doctor.stdout)["checks"]
    return {
        "lint_format_findings": [
            f"{f['severity']} {f['check']}: {f['message']}"
            for f in findings
            if f["check"] in LINT_FORMAT_CHECKS and f["severity"] != "info"
        ],
        "lint_crashed_checks": sorted({f["check"] for f in findings if f["check"].endswith("_CRASHED")}),
        "lint_kinematic_findings": sum(1 for f in findings if f["check"] not in LINT_FORMAT_CHECKS),
        "doctor": {c["name"]: c["severity"] for c in checks},
    }


def main() -> int:
    os.environ.setdefault("HF_LEROBOT_HOME", tempfile.mkdtemp(prefix="lerobot-home-"))
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    args = sys.argv[1:]
    linted = set(args[args.index("--lint") + 1 :]) if "--lint" in args else set()
    out = []
    for arg in (a for a in args if a != "--lint"):
        try:
            out.append({**check(Path(arg)), **(lint(Path(arg)) if arg in linted else {})})
        except Exception as e:  # noqa: BLE001 - report which dataset LeRobot refused
            print(f"{arg}: LeRobot 0.4.4 refused it: {type(e).__name__}: {e}", file=sys.stderr)
            return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
