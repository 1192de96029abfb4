"""gym-aloha's insertion with its cameras off, for the bridge's benchmark.

`python:gym_envs.aloha:insertion` is gym-aloha 0.1.5's own
`gym_aloha/AlohaInsertion-v0` (dm_control on MuJoCo) with rendering replaced
by zeros (three 640x480 software-GL cameras per step would be the whole
cost) and its observation reduced to the 14 joint positions (`agent_pos`):
gym-aloha 0.1.5 has no state-only observation type of its own. Needs
gym-aloha, dm-control and MuJoCo (`make bench-setup` installs them into
.venv-ref; run with DEMO_SCORE_PYTHON=.venv-ref/bin/python).
"""

import numpy as np


def insertion(max_episode_steps=400):
    import dm_control.mujoco

    dm_control.mujoco.Physics.render = lambda self, *a, **k: np.zeros((8, 8, 3), dtype=np.uint8)
    import gymnasium as gym
    import gym_aloha  # noqa: F401  (registers the env)

    env = gym.make(
        "gym_aloha/AlohaInsertion-v0",
        obs_type="pixels_agent_pos",
        observation_width=8,
        observation_height=8,
        max_episode_steps=max_episode_steps,
    )
    return gym.wrappers.FilterObservation(env, ["agent_pos"])
