"""gym-aloha's own env for `demo-score perf sim --task aloha-insertion`:
env steps/s of `gym_aloha/AlohaInsertion-v0` (dm_control under gymnasium) with
rendering replaced by zeros, one core, the same actions as demo-score's run.
Needs the packages `make bench-setup` installs into .venv-ref. Prints one JSON line.

Usage: python bench_gym_aloha.py ACTIONS.json EPISODES
"""
import json
import sys
import time

import numpy as np
import dm_control.mujoco

# Every step renders three 640x480 cameras (~1 step/s in software GL): off.
dm_control.mujoco.Physics.render = lambda self, *a, **k: np.zeros((480, 640, 3), dtype=np.uint8)

import gymnasium as gym  # noqa: E402
import gym_aloha  # noqa: E402,F401
import mujoco  # noqa: E402


def main():
    actions = [np.asarray(a, dtype=np.float64) for a in json.load(open(sys.argv[1]))]
    episodes = int(sys.argv[2])
    env = gym.make("gym_aloha/AlohaInsertion-v0", obs_type="pixels_agent_pos", max_episode_steps=1000)
    env.reset(seed=0)
    steps = 0
    t0 = time.perf_counter()
    for seed in range(episodes):
        env.reset(seed=seed)
        for t in range(400):
            env.step(actions[min(t, len(actions) - 1)])
            steps += 1
    secs = time.perf_counter() - t0
    print(json.dumps({"steps_per_s": steps / secs, "mujoco": mujoco.__version__}))


if __name__ == "__main__":
    main()
