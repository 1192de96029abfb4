"""Write the LeRobot-recorded fixture with LeRobot 0.4.4's own writer.

  .venv-lerobot/bin/python tools/make_lerobot_recorded.py crates/data/tests/fixtures/lerobot_recorded

`LeRobotDataset.create`, `add_frame`, `save_episode` and `finalize`, as `lerobot-record` drives
them, write four datasets in that folder:
- `demos/`: 12 demos of a 4-d state and 2-d action, task "reach the goal"; the six even ones
  stay near +1 (the strategy that works), the six odd ones near -1;
- `rollouts_0..2/`: three checkpoints' rollouts in `lerobot-eval`'s episode layout, with
  `next.reward` (float32 (1,)), `next.done` and `next.success` (bool (1,)) per frame; a
  successful rollout's states lie near +1, a failed one's near -1, and checkpoints succeed
  4, 6 and 8 of 12.

So `demo-score curate` on them must keep the even demos and drop the odd ones. Deterministic
(numpy seed 0); committed, so the tests read them without LeRobot installed.
"""

import shutil
import sys
from pathlib import Path

import numpy as np

FPS = 20
TASK = "reach the goal"
FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (4,), "names": None},
    "action": {"dtype": "float32", "shape": (2,), "names": None},
}
OUTCOMES = {
    "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
    "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    "next.success": {"dtype": "bool", "shape": (1,), "names": None},
}


def episode(rng, centre: float, frames: int) -> tuple[np.ndarray, np.ndarray]:
    drift = np.linspace(0.0, 0.5, frames, dtype=np.float32)[:, None]
    state = (centre + 0.3 * rng.standard_normal((frames, 4)) + drift).astype(np.float32)
    action = (0.5 * state[:, :2]).astype(np.float32)
    return state, action


def write(root: Path, episodes: list[tuple[np.ndarray, np.ndarray, bool | None]]) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = dict(FEATURES)
    recorded = episodes[0][2] is not None
    if recorded:
        features.update(OUTCOMES)
    ds = LeRobotDataset.create(f"local/{root.name}", FPS, features, root=root, use_videos=False)
    for state, action, success in episodes:
        n = len(state)
        for t in range(n):
            frame = {"observation.state": state[t], "action": action[t], "task": TASK}
            if recorded:
                last = t == n - 1
                frame["next.reward"] = np.array([1.0 if (last and success) else 0.0], np.float32)
                frame["next.done"] = np.array([last], bool)
                frame["next.success"] = np.array([bool(last and success)], bool)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()


def main() -> int:
    out = Path(sys.argv[1])
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    rng = np.random.default_rng(0)
    demos = []
    for i in range(12):
        state, action = episode(rng, 1.0 if i % 2 == 0 else -1.0, int(rng.integers(15, 26)))
        demos.append((state, action, None))
    write(out / "demos", demos)
    for c, successes in enumerate([4, 6, 8]):
        rollouts = []
        for i in range(12):
            ok = i < successes
            state, action = episode(rng, 1.0 if ok else -1.0, int(rng.integers(15, 26)))
            rollouts.append((state, action, ok))
        write(out / f"rollouts_{c}", rollouts)
    return 0


if __name__ == "__main__":
    sys.exit(main())
