"""Python reference for `demo-score perf sim --task aloha-insertion`: env
steps/s of gym-aloha's insertion task code (action mapping, reward,
observations) on Python `mujoco` of the same wheel, rendering off, one core.

dm_control is stubbed as in aloha_parity.py: this skips dm_control's own
per-step overhead, so it is a *faster* Python baseline than the gym-aloha
env itself. Prints one JSON line.

Usage: python bench_aloha_python.py ACTIONS.json EPISODES
  ACTIONS.json: the 14-d joint actions of one episode (demo-score writes the
  peg-center demo's), replayed for every episode.
"""
import json
import os
import sys
import time

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from aloha_parity import Scene  # noqa: E402


def main():
    actions = [np.asarray(a, dtype=np.float64) for a in json.load(open(sys.argv[1]))]
    episodes = int(sys.argv[2])
    scene = Scene()
    sim, physics = scene.sim, scene.physics
    steps = 0
    t0 = time.perf_counter()
    for seed in range(episodes):
        scene.reset(seed)
        for t in range(400):
            scene.step(actions[min(t, len(actions) - 1)])
            scene.task.get_reward(physics)
            # The observation gym-aloha builds (qpos, qvel, env_state), without images.
            sim.BimanualViperXTask.get_qpos(physics)
            sim.BimanualViperXTask.get_qvel(physics)
            sim.InsertionTask.get_env_state(physics)
            steps += 1
    secs = time.perf_counter() - t0
    print(json.dumps({"episodes": episodes, "steps": steps, "seconds": secs, "steps_per_s": steps / secs, "mujoco": mujoco.__version__}))


if __name__ == "__main__":
    main()
